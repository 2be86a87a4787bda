"""Build catalog instances out of primitives (and UV-mapped meshes for the textured parts).

Each instance becomes one mocap body holding a handful of geoms, in a local frame with z up and the
origin at the centre of the object's bounding box, so it rests on a surface at height ``half_z``.
Labels face local -x (the robot, when the object is placed with identity orientation); flat objects
(book, wallet, badge, phone) lie with their decorated face up (+z) and read upright along local +y.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from .catalog import ObjectInstance
from .meshes import UvMesh, box, frustum
from .textures import make_texture

#: Geom group of hidden geoms (not drawn by the simulator's scene options).
HIDDEN_GROUP = 5
#: Categories whose objects are flat and are shown to the robot face-on.
FLAT_CATEGORIES = frozenset({"book", "wallet", "badge", "phone"})

_BLACK = (0.05, 0.05, 0.05, 1.0)
_SILVER = (0.78, 0.79, 0.8, 1.0)
_DARK_INSIDE = (0.12, 0.1, 0.09, 1.0)


@dataclass(frozen=True)
class ObjectGeometry:
    """Size of a built object in its local frame.

    Attributes:
        half_extents: (hx, hy, hz) half sizes of the bounding box in metres.
        radius: radius of the bounding sphere about the origin in metres.
    """

    half_extents: tuple[float, float, float]

    @property
    def radius(self) -> float:
        return float(np.linalg.norm(self.half_extents))


def _rgba(c: tuple[float, float, float], a: float = 1.0) -> list[float]:
    return [c[0], c[1], c[2], a]


def _quat_z_to(direction: np.ndarray) -> list[float]:
    """Quaternion rotating local +z onto ``direction`` (used to orient ellipsoids)."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    q = np.zeros(4)
    mujoco.mju_quatZ2Vec(q, d)
    return q.tolist()


class _Builder:
    """Adds geoms of one instance to a mocap body; keeps names unique per instance."""

    def __init__(self, spec: mujoco.MjSpec, body: mujoco.MjsBody, inst: ObjectInstance) -> None:
        self.spec, self.body, self.inst = spec, body, inst
        self.n = 0
        self.material: str | None = None

    def textured(self, width: int, height: int) -> str:
        """Create the instance's texture (``width`` x ``height`` px) and material; return the material."""
        img = make_texture(self.inst, width, height)
        tex = self.spec.add_texture(name=f"tex_{self.inst.name}", type=mujoco.mjtTexture.mjTEXTURE_2D,
                                    width=width, height=height, nchannel=3)
        tex.data = img.tobytes()
        mat = self.spec.add_material(name=f"mat_{self.inst.name}", specular=0.25, shininess=0.3)
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
        self.material = mat.name
        return mat.name

    def _geom(self, **kw) -> mujoco.MjsGeom:
        self.n += 1
        return self.body.add_geom(name=f"{self.inst.name}/g{self.n}", contype=0, conaffinity=0,
                                  group=HIDDEN_GROUP, **kw)

    def mesh(self, m: UvMesh, pos=(0, 0, 0), quat=(1, 0, 0, 0)) -> None:
        """Add a textured mesh geom (the material must exist)."""
        mesh = self.spec.add_mesh(name=f"mesh_{self.inst.name}_{self.n}")
        mesh.uservert = m.vert.ravel().tolist()
        mesh.userface = m.face.ravel().tolist()
        mesh.usertexcoord = m.uv.ravel().tolist()
        mesh.userfacetexcoord = m.face_uv.ravel().tolist()
        self._geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh.name, material=self.material,
                   pos=list(pos), quat=list(quat))

    def prim(self, kind: str, size, rgba, pos=(0, 0, 0), quat=(1, 0, 0, 0), fromto=None) -> None:
        """Add a primitive: kind in box, sphere, capsule, cylinder, ellipsoid; sizes as in MJCF."""
        gtype = getattr(mujoco.mjtGeom, f"mjGEOM_{kind.upper()}")
        size = list(size) + [0.0] * (3 - len(size))
        if fromto is not None:
            g = self._geom(type=gtype, size=size, rgba=list(rgba))
            g.fromto = list(fromto)
        else:
            self._geom(type=gtype, size=size, rgba=list(rgba), pos=list(pos), quat=list(quat))


# ---------------------------------------------------------------------------- categories
def _sodacan(b: _Builder, i: ObjectInstance) -> tuple[float, float, float]:
    r, h = i.param("radius"), i.param("height")
    b.textured(256, 128)
    rim = 0.007
    b.mesh(frustum(r, r, h / 2 - rim))
    b.prim("cylinder", (r * 0.9, rim / 2), _SILVER, pos=(0, 0, -h / 2 + rim / 2))
    b.prim("cylinder", (r * 0.86, rim / 2), _SILVER, pos=(0, 0, h / 2 - rim / 2))
    b.prim("box", (r * 0.25, r * 0.12, 0.0008), (0.6, 0.6, 0.62, 1), pos=(-r * 0.35, 0, h / 2 + 0.0008))
    return r, r, h / 2


def _mug(b: _Builder, i: ObjectInstance) -> tuple[float, float, float]:
    r, h, taper = i.param("radius"), i.param("height"), i.param("taper")
    rt = r * (1 + taper)
    b.textured(256, 128)
    b.mesh(frustum(r, rt, h / 2))
    b.prim("cylinder", (rt * 0.9, 0.0015), _DARK_INSIDE, pos=(0, 0, h / 2 - 0.001))
    hr, out = 0.0075, rt + 0.028
    c = _rgba(i.colors[0])
    zt, zb = h * 0.3, -h * 0.25
    b.prim("capsule", (hr,), c, fromto=(0, r * 0.9, zt, 0, out, zt - 0.004))
    b.prim("capsule", (hr,), c, fromto=(0, out, zt - 0.004, 0, out, zb + 0.004))
    b.prim("capsule", (hr,), c, fromto=(0, out, zb + 0.004, 0, r * 0.9, zb))
    return rt, out + hr, h / 2


def _cup(b: _Builder, i: ObjectInstance) -> tuple[float, float, float]:
    r, ratio, h = i.param("radius"), i.param("top_ratio"), i.param("height")
    rt = r * ratio
    b.textured(256, 128)
    b.mesh(frustum(r, rt, h / 2))
    b.prim("cylinder", (rt * 1.04, 0.0025), _rgba(i.colors[2]), pos=(0, 0, h / 2 - 0.0025))
    b.prim("cylinder", (rt * 0.96, 0.001), (0.85, 0.82, 0.75, 1), pos=(0, 0, h / 2 + 0.0005))
    return rt * 1.04, rt * 1.04, h / 2


def _bottle(b: _Builder, i: ObjectInstance) -> tuple[float, float, float]:
    r, hb, neck = i.param("radius"), i.param("height"), i.param("neck")
    cap = 0.02
    total = hb + 0.6 * r + neck + cap
    z0 = -total / 2
    b.textured(256, 128)
    b.mesh(frustum(r, r, hb / 2), pos=(0, 0, z0 + hb / 2))
    body_rgba = _rgba(i.colors[1])
    b.prim("ellipsoid", (r, r, 0.8 * r), body_rgba, pos=(0, 0, z0 + hb))
    b.prim("cylinder", (0.38 * r, neck / 2), body_rgba, pos=(0, 0, z0 + hb + 0.6 * r + neck / 2))
    b.prim("cylinder", (0.45 * r, cap / 2), _rgba(i.colors[2]), pos=(0, 0, z0 + hb + 0.6 * r + neck + cap / 2))
    return r, r, total / 2


def _sprayer(b: _Builder, i: ObjectInstance) -> tuple[float, float, float]:
    r, hb = i.param("radius"), i.param("height")
    neck, head_h = 0.025, 0.022
    total = hb + 0.5 * r + neck + head_h
    z0 = -total / 2
    b.textured(256, 128)
    b.mesh(frustum(r, r * 0.85, hb / 2), pos=(0, 0, z0 + hb / 2))
    b.prim("ellipsoid", (r * 0.85, r * 0.85, 0.5 * r), _rgba(i.colors[1]), pos=(0, 0, z0 + hb))
    zn = z0 + hb + 0.5 * r
    acc = _rgba(i.colors[2])
    b.prim("cylinder", (0.35 * r, neck / 2), acc, pos=(0, 0, zn + neck / 2 - 0.005))
    zh = zn + neck + head_h / 2 - 0.004
    b.prim("box", (0.016, 0.03, head_h / 2), acc, pos=(0, 0.012, zh))
    b.prim("cylinder", (0.006, 0.008), _BLACK, pos=(0, 0.048, zh), quat=(0.7071, 0.7071, 0, 0))
    b.prim("box", (0.008, 0.005, 0.022), acc, pos=(0, 0.03, zh - 0.03), quat=(0.9659, 0.2588, 0, 0))
    return r, 0.056, total / 2


def _flower(b: _Builder, i: ObjectInstance) -> tuple[float, float, float]:
    pr, ph, stem = i.param("pot_radius"), i.param("pot_height"), i.param("stem")
    n, ps = int(i.param("petals")), i.param("petal_size")
    total = ph + stem + ps
    z0 = -total / 2
    b.textured(256, 128)
    b.mesh(frustum(pr * 0.75, pr, ph / 2), pos=(0, 0, z0 + ph / 2))
    b.prim("cylinder", (pr * 0.92, 0.002), (0.3, 0.2, 0.1, 1), pos=(0, 0, z0 + ph - 0.001))
    green = (0.15, 0.5 + 0.2 * i.colors[2][1], 0.15, 1)
    top = np.array([0.0, 0.0, z0 + ph + stem])
    b.prim("capsule", (0.0045,), green, fromto=(0, 0, z0 + ph - 0.005, *top))
    for side in (-1, 1):
        zl = z0 + ph + stem * 0.4
        b.prim("ellipsoid", (0.006, 0.022, 0.004), green, pos=(0, side * 0.02, zl),
               quat=_quat_z_to(np.array([0.0, side * 0.3, 1.0])))
    # blossom tilted 45 deg toward local -x so it shows both to a facing robot and from above
    normal = np.array([-0.7071, 0.0, 0.7071])
    e1 = np.array([0.0, 1.0, 0.0])
    e2 = np.cross(normal, e1)
    petal_rgba = _rgba(i.colors[1])
    for k in range(n):
        a = 2 * np.pi * k / n
        d = np.cos(a) * e1 + np.sin(a) * e2
        # ellipsoid: long axis along d, flat along normal
        x_ax, z_ax = d, normal
        y_ax = np.cross(z_ax, x_ax)
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, np.stack([x_ax, y_ax, z_ax], 1).ravel())
        b.prim("ellipsoid", (ps, ps * 0.45, ps * 0.12), petal_rgba, pos=top + d * ps * 0.9, quat=q.tolist())
    b.prim("sphere", (ps * 0.45,), _rgba(i.colors[2]), pos=top)
    return max(pr, ps * 1.9), max(pr, ps * 1.9), total / 2


def _book(b: _Builder, i: ObjectInstance) -> tuple[float, float, float]:
    hx, hy, hz = i.param("width") / 2, i.param("length") / 2, i.param("thickness") / 2
    b.textured(128, 192)
    board = 0.0015
    b.mesh(box(hx, hy, board), pos=(0, 0, hz - board))
    cover = _rgba(i.colors[0])
    b.prim("box", (hx, hy, board), cover, pos=(0, 0, -hz + board))
    b.prim("box", (0.002, hy, hz), cover, pos=(-hx + 0.002, 0, 0))
    b.prim("box", (hx - 0.004, hy - 0.004, hz - 2 * board), (0.93, 0.91, 0.84, 1), pos=(0.0, 0, 0))
    return hx, hy, hz


def _wallet(b: _Builder, i: ObjectInstance) -> tuple[float, float, float]:
    hx, hy, hz = i.param("width") / 2, i.param("length") / 2, i.param("thickness") / 2
    b.textured(256, 192)
    b.mesh(box(hx, hy, hz))
    b.prim("box", (hx * 0.28, 0.011, 0.0015), _rgba(i.colors[1]), pos=(hx * 0.72, 0, hz + 0.0012))
    b.prim("sphere", (0.0045,), _SILVER, pos=(hx * 0.75, 0, hz + 0.002))
    return hx, hy, hz + 0.003


def _badge(b: _Builder, i: ObjectInstance) -> tuple[float, float, float]:
    hx, hy, hz = i.param("width") / 2, i.param("length") / 2, 0.0012
    b.textured(128, 192)
    b.mesh(box(hx, hy, hz))
    b.prim("box", (0.011, 0.006, 0.0025), (0.55, 0.55, 0.58, 1), pos=(0, hy + 0.004, 0))
    b.prim("box", (0.006, 0.02, 0.0008), _rgba(i.colors[2]), pos=(0, hy + 0.028, 0))
    return hx, hy + 0.048, 0.0025


def _phone(b: _Builder, i: ObjectInstance) -> tuple[float, float, float]:
    hx, hy, hz = i.param("width") / 2, i.param("length") / 2, i.param("thickness") / 2
    b.textured(128, 256)
    b.mesh(box(hx, hy, hz))
    b.prim("box", (0.011, 0.011, 0.0008), _BLACK, pos=(-hx * 0.55, hy * 0.8, -hz - 0.0008))
    return hx, hy, hz + 0.0016


def _toy(b: _Builder, i: ObjectInstance) -> tuple[float, float, float]:
    s = i.param("size")
    main, second, acc = (_rgba(c) for c in i.colors)
    z0 = -s / 2
    if i.style == "bear":
        b.prim("ellipsoid", (0.26 * s, 0.3 * s, 0.3 * s), main, pos=(0, 0, z0 + 0.3 * s))
        b.prim("sphere", (0.2 * s,), main, pos=(0, 0, z0 + 0.75 * s))
        for side in (-1, 1):
            b.prim("sphere", (0.075 * s,), main, pos=(0, side * 0.15 * s, z0 + 0.92 * s))
            b.prim("capsule", (0.07 * s,), main, fromto=(-0.05 * s, side * 0.26 * s, z0 + 0.45 * s,
                                                          -0.12 * s, side * 0.33 * s, z0 + 0.25 * s))
            b.prim("sphere", (0.022 * s,), _BLACK, pos=(-0.18 * s, side * 0.07 * s, z0 + 0.8 * s))
        b.prim("ellipsoid", (0.08 * s, 0.09 * s, 0.07 * s), second, pos=(-0.17 * s, 0, z0 + 0.7 * s))
        b.prim("ellipsoid", (0.03 * s, 0.17 * s, 0.17 * s), acc, pos=(-0.24 * s, 0, z0 + 0.3 * s))
        return 0.3 * s, 0.4 * s, s / 2
    if i.style == "duck":
        b.prim("ellipsoid", (0.3 * s, 0.42 * s, 0.28 * s), main, pos=(0, 0, z0 + 0.28 * s))
        b.prim("sphere", (0.2 * s,), main, pos=(0, -0.22 * s, z0 + 0.72 * s))
        b.prim("ellipsoid", (0.06 * s, 0.14 * s, 0.04 * s), acc, pos=(0, -0.44 * s, z0 + 0.7 * s))
        for side in (-1, 1):
            b.prim("sphere", (0.03 * s,), _BLACK, pos=(side * 0.15 * s, -0.3 * s, z0 + 0.8 * s))
            b.prim("ellipsoid", (0.05 * s, 0.25 * s, 0.15 * s), second, pos=(side * 0.27 * s, 0.05 * s, z0 + 0.32 * s))
        return 0.32 * s, 0.58 * s, s / 2
    if i.style == "car":
        b.prim("box", (0.22 * s, 0.5 * s, 0.14 * s), main, pos=(0, 0, z0 + 0.36 * s))
        b.prim("box", (0.2 * s, 0.26 * s, 0.14 * s), second, pos=(0, 0.04 * s, z0 + 0.64 * s))
        b.prim("box", (0.205 * s, 0.2 * s, 0.09 * s), (0.6, 0.8, 0.9, 1), pos=(0, 0.04 * s, z0 + 0.66 * s))
        for sx in (-1, 1):
            for sy in (-1, 1):
                b.prim("cylinder", (0.16 * s, 0.05 * s), _BLACK, pos=(sx * 0.22 * s, sy * 0.3 * s, z0 + 0.16 * s),
                       quat=(0.7071, 0, 0.7071, 0))
        b.prim("box", (0.005 * s, 0.08 * s, 0.04 * s), acc, pos=(-0.223 * s, -0.38 * s, z0 + 0.4 * s))
        return 0.27 * s, 0.5 * s, s / 2
    # robot figure
    b.prim("box", (0.18 * s, 0.24 * s, 0.22 * s), main, pos=(0, 0, z0 + 0.3 * s))
    b.prim("box", (0.15 * s, 0.17 * s, 0.14 * s), second, pos=(0, 0, z0 + 0.68 * s))
    b.prim("cylinder", (0.015 * s, 0.06 * s), _SILVER, pos=(0, 0, z0 + 0.88 * s))
    b.prim("sphere", (0.05 * s,), acc, pos=(0, 0, z0 + 0.95 * s))
    for side in (-1, 1):
        b.prim("sphere", (0.035 * s,), acc, pos=(-0.15 * s, side * 0.07 * s, z0 + 0.7 * s))
        b.prim("box", (0.05 * s, 0.05 * s, 0.18 * s), second, pos=(0, side * 0.3 * s, z0 + 0.3 * s))
    b.prim("box", (0.005 * s, 0.12 * s, 0.06 * s), acc, pos=(-0.182 * s, 0, z0 + 0.32 * s))
    return 0.18 * s, 0.35 * s, s / 2


_BUILDERS = {
    "sodacan": _sodacan, "mug": _mug, "cup": _cup, "bottle": _bottle, "sprayer": _sprayer,
    "flower": _flower, "book": _book, "wallet": _wallet, "badge": _badge, "phone": _phone, "toy": _toy,
}


def add_object(spec: mujoco.MjSpec, inst: ObjectInstance) -> ObjectGeometry:
    """Add ``inst`` as a hidden mocap body named ``obj_<name>`` to ``spec``.

    Returns:
        the object's bounding box in its local frame.

    Raises:
        ValueError: if the category has no builder.
    """
    if inst.category not in _BUILDERS:
        raise ValueError(f"no builder for category {inst.category!r}; known: {sorted(_BUILDERS)}")
    body = spec.worldbody.add_body(name=f"obj_{inst.name}", mocap=True, pos=[0, 0, -20])
    hx, hy, hz = _BUILDERS[inst.category](_Builder(spec, body, inst), inst)
    return ObjectGeometry((float(hx), float(hy), float(hz)))
