"""UV-mapped meshes for textured catalog objects.

MuJoCo maps 2-D textures onto primitive geoms by a planar projection, which smears a label around a
cylinder; these small meshes carry explicit texture coordinates instead. Texture layout: see
:mod:`r1det.sim.textures` (decorated area ``v in [0, MAIN_FRACTION]``, row 0 at the top; solid edge band
at :data:`~r1det.sim.textures.EDGE_UV`).

Every builder returns a :class:`UvMesh` in the object's local frame (metres, z up).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .textures import EDGE_UV, MAIN_FRACTION


@dataclass(frozen=True)
class UvMesh:
    """Triangle mesh with per-corner texture coordinates.

    Attributes:
        vert: float64 [V, 3] vertex positions (metres).
        face: int32 [F, 3] vertex indices, counter-clockwise seen from outside.
        uv: float64 [T, 2] texture coordinates.
        face_uv: int32 [F, 3] indices into ``uv`` for each face corner.
    """

    vert: np.ndarray
    face: np.ndarray
    uv: np.ndarray
    face_uv: np.ndarray


def frustum(r_bottom: float, r_top: float, half_height: float, segments: int = 24) -> UvMesh:
    """Closed truncated cone (a cylinder when the radii match) about the z axis, centred at the origin.

    The side carries the decorated texture area wrapped once around: ``u = 0.5`` faces local -x
    (where labels are centred), ``v = 0`` at the top rim. Both caps use the edge band.
    """
    if min(r_bottom, r_top, half_height) <= 0 or segments < 3:
        raise ValueError(f"frustum needs positive radii/height and >= 3 segments, got "
                         f"{r_bottom}, {r_top}, {half_height}, {segments}")
    n = segments
    ang = np.pi + 2 * np.pi * (np.arange(n + 1) / n - 0.5)  # u=0.5 -> angle pi (facing -x)
    ring_b = np.stack([r_bottom * np.cos(ang), r_bottom * np.sin(ang), np.full(n + 1, -half_height)], 1)
    ring_t = np.stack([r_top * np.cos(ang), r_top * np.sin(ang), np.full(n + 1, half_height)], 1)
    centers = np.array([[0, 0, -half_height], [0, 0, half_height]])
    vert = np.concatenate([ring_b, ring_t, centers])  # bottom 0..n, top n+1..2n+1, centres 2n+2, 2n+3
    u = np.arange(n + 1) / n
    uv = np.concatenate([np.stack([u, np.full(n + 1, MAIN_FRACTION)], 1),
                         np.stack([u, np.zeros(n + 1)], 1), [EDGE_UV]])
    e = 2 * (n + 1)  # index of the edge uv
    faces, fuv = [], []
    for i in range(n):
        b0, b1, t0, t1 = i, i + 1, n + 1 + i, n + 2 + i
        faces += [(b0, b1, t1), (b0, t1, t0)]
        fuv += [(b0, b1, t1), (b0, t1, t0)]
        faces += [(2 * n + 2, b1, b0), (2 * n + 3, t0, t1)]  # caps, outward normals
        fuv += [(e, e, e), (e, e, e)]
    return UvMesh(vert, np.asarray(faces, np.int32), np.asarray(uv, float), np.asarray(fuv, np.int32))


def box(hx: float, hy: float, hz: float) -> UvMesh:
    """Box centred at the origin with half sizes ``hx, hy, hz`` (metres).

    The +z face shows the decorated area upright when read with local +x to the right and +y up; the
    -z face shows it too (mirrored so it also reads correctly from below); the four sides use the edge band.
    """
    if min(hx, hy, hz) <= 0:
        raise ValueError(f"box half sizes must be positive, got {hx}, {hy}, {hz}")
    sx = np.array([-1, 1, 1, -1])
    sy = np.array([-1, -1, 1, 1])
    top = np.stack([sx * hx, sy * hy, np.full(4, hz)], 1)
    bot = np.stack([sx * hx, sy * hy, np.full(4, -hz)], 1)
    vert = np.concatenate([bot, top])  # bottom 0..3, top 4..7
    uv_top = np.stack([(sx + 1) / 2, (1 - sy) / 2 * MAIN_FRACTION], 1)
    uv_bot = np.stack([(1 - sx) / 2, (1 - sy) / 2 * MAIN_FRACTION], 1)
    uv = np.concatenate([uv_top, uv_bot, [EDGE_UV]])
    e = 8
    faces = [(4, 5, 6), (4, 6, 7), (0, 2, 1), (0, 3, 2)]
    fuv = [(0, 1, 2), (0, 2, 3), (4, 6, 5), (4, 7, 6)]
    sides = [(0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    for a, b, c, d in sides:
        faces += [(a, b, c), (a, c, d)]
        fuv += [(e, e, e), (e, e, e)]
    return UvMesh(vert, np.asarray(faces, np.int32), uv, np.asarray(fuv, np.int32))
