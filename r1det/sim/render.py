"""Two-pass RGB-D + segmentation renderer on one offscreen OpenGL context.

``mujoco.Renderer`` renders the scene once per output (RGB, depth, segmentation), i.e. three times per
frame. This class follows its recipe (same public calls: ``GLContext``, ``MjrContext``,
``mjv_updateScene``, ``mjr_render``, ``mjr_readPixels``) but reads depth together with the segmentation
ids in the same pass, so a full RGB-D-GT frame costs two renders. One instance per image size; the
scene (geoms of a camera view) is built once per camera and drawn by both passes.
"""
from __future__ import annotations

import contextlib

import mujoco
import numpy as np


def _gl_context_class() -> type:
    """The GLContext class of the configured backend (see ``r1det.sim.GL_BACKEND``)."""
    from . import GL_BACKEND  # noqa: PLC0415  (set by the package before mujoco is used)

    if GL_BACKEND == "egl":
        from mujoco.egl import GLContext  # noqa: PLC0415
    elif GL_BACKEND == "osmesa":
        from mujoco.osmesa import GLContext  # noqa: PLC0415
    else:
        GLContext = mujoco.GLContext  # noqa: N806
    return GLContext


class CameraRenderer:
    """Offscreen renderer for one image size.

    Args:
        model: the compiled model (its textures are uploaded once, here).
        width, height: image size in pixels (must fit the model's offscreen buffer).
        max_geom: capacity of the scene (visible geoms per view).
    """

    def __init__(self, model: mujoco.MjModel, width: int, height: int, max_geom: int = 2000) -> None:
        if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
            raise ValueError(f"{width}x{height} exceeds the offscreen buffer "
                             f"{model.vis.global_.offwidth}x{model.vis.global_.offheight}")
        self.model, self.width, self.height = model, width, height
        self._gl = _gl_context_class()(width, height)
        with self._current():
            self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100.value)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._ctx)
            self._ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scene = mujoco.MjvScene(model, maxgeom=max_geom)
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._rgb = np.empty((height, width, 3), np.uint8)
        self._seg = np.empty((height, width, 3), np.uint8)
        self._zbuf = np.empty((height, width), np.float32)
        self.shadows = False

    def _current(self) -> contextlib.AbstractContextManager:
        """Make the GL context current for a block and release it afterwards, so the renderer can be
        used from any thread (a context can be current in one thread only)."""
        as_current = getattr(self._gl, "as_current", None)
        if as_current is not None:
            return as_current()
        self._gl.make_current()
        return contextlib.nullcontext()

    def render(self, data: mujoco.MjData, camera_id: int, option: mujoco.MjvOption,
               geom_label: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Render camera ``camera_id``.

        Args:
            data: simulation state (kinematics must be up to date).
            camera_id: fixed camera id.
            option: visualisation options (geom groups to draw).
            geom_label: int32 [ngeom] label per model geom (-1 for "not an object").

        Returns:
            rgb uint8 [H, W, 3]; depth float32 [H, W] metres along the optical axis (0 where nothing);
            label int32 [H, W] ``geom_label`` of the visible geom at each pixel (-1 where none).
        """
        if self._ctx is None:
            raise RuntimeError("render called after close()")
        with self._current():
            self._draw(data, camera_id, option)
        scn = self._scene
        # segid + 1 is encoded in the 24-bit colour; 0 is background
        seg = self._seg.astype(np.int32)
        segid = seg[..., 0] | (seg[..., 1] << 8) | (seg[..., 2] << 16)
        lut = np.full(scn.ngeom + 1, -1, np.int32)
        geom_type = mujoco.mjtObj.mjOBJ_GEOM
        for g in scn.geoms[: scn.ngeom]:
            if g.segid >= 0 and g.objtype == geom_type:
                lut[g.segid + 1] = geom_label[g.objid]
        label = lut[np.minimum(segid, scn.ngeom)]
        depth = self._linear_depth(self._zbuf)
        depth[segid == 0] = 0.0
        # OpenGL rows start at the bottom
        return self._rgb[::-1].copy(), depth[::-1].copy(), label[::-1].copy()

    def _draw(self, data: mujoco.MjData, camera_id: int, option: mujoco.MjvOption) -> None:
        """Both passes into the read-back buffers (the GL context must be current)."""
        self._cam.fixedcamid = camera_id
        scn = self._scene
        mujoco.mjv_updateScene(self.model, data, option, None, self._cam, mujoco.mjtCatBit.mjCAT_ALL.value, scn)
        scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self.shadows
        scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        scn.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
        # pass 1: colour
        scn.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = False
        scn.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = False
        mujoco.mjr_render(self._rect, scn, self._ctx)
        mujoco.mjr_readPixels(self._rgb, None, self._rect, self._ctx)
        # pass 2: segmentation ids (flat colours) and depth from the same pass
        scn.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = True
        scn.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
        mujoco.mjr_render(self._rect, scn, self._ctx)
        mujoco.mjr_readPixels(self._seg, self._zbuf, self._rect, self._ctx)
        scn.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = False
        scn.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = False

    def _linear_depth(self, z: np.ndarray) -> np.ndarray:
        """Reverse-Z depth buffer (mjDEPTH_ZEROFAR) -> metres, the inverse of the perspective projection
        MuJoCo uses (same formula as ``mujoco.Renderer``)."""
        extent = self.model.stat.extent
        near = np.float32(self.model.vis.map.znear * extent)
        far = np.float32(self.model.vis.map.zfar * extent)
        c_coef = -(far + near) / (far - near)
        d_coef = -(np.float32(2) * far * near) / (far - near)
        c_coef = np.float32(-0.5) * c_coef - np.float32(0.5)
        d_coef = np.float32(-0.5) * d_coef
        return (d_coef / (z.astype(np.float64) + c_coef)).astype(np.float32)

    def close(self) -> None:
        """Free the GL resources (idempotent)."""
        if self._ctx is not None:
            with self._current():
                self._ctx.free()
            self._ctx = None
            self._gl.free()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: GL may already be gone
            pass
