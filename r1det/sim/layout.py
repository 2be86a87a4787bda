"""Table-top arrangements: where a set of objects stands on the table."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .objects import ObjectGeometry

#: Table area used for object centres (world x forward, y left; metres), visible from head and chest:
#: |y| <= Y_HALF_NEAR + Y_SLOPE * (x - TABLE_X[0]), a trapezoid following the chest camera's view.
TABLE_X = (0.45, 0.74)
Y_HALF_NEAR = 0.13
Y_SLOPE = 0.45
GAP_M = 0.02


def table_layout(geoms: Sequence[ObjectGeometry], rng: np.random.Generator, tries: int = 300) -> np.ndarray:
    """Positions and headings for objects on the table.

    Footprints are circles of radius ``max(hx, hy)`` (the object may turn). Objects are placed from
    the tallest down; the taller half draws its x from the far half of the table and the rest from the
    near half (so tall objects hide less of the others); overlapping draws are rejected, and the required gap
    shrinks after a failed round so that a long object list still gets a layout.

    Args:
        geoms: bounding boxes of the objects (in their table resting frame).
        rng: random generator (an arrangement is a seed).

    Returns:
        float [N, 3] rows (x, y, yaw): metres, metres, radians (yaw within +-0.8). Empty [0, 3] for no objects.
    """
    n = len(geoms)
    if n == 0:
        return np.zeros((0, 3))
    radius = np.array([max(g.half_extents[0], g.half_extents[1]) for g in geoms])
    order = np.argsort([-g.half_extents[2] for g in geoms], kind="stable")
    x_mid = (TABLE_X[0] + TABLE_X[1]) / 2
    gap = GAP_M
    pts = np.zeros((n, 2))
    for _round in range(40):
        done: list[int] = []
        for rank, i in enumerate(order):
            x_lo, x_hi = (x_mid, TABLE_X[1]) if rank < n // 2 else (TABLE_X[0], x_mid + 0.05)
            for _ in range(tries):
                x = rng.uniform(x_lo, x_hi)
                y_half = Y_HALF_NEAR + Y_SLOPE * (x - TABLE_X[0])
                p = np.array([x, rng.uniform(-y_half, y_half)])
                if all(np.linalg.norm(p - pts[j]) >= radius[i] + radius[j] + gap for j in done):
                    pts[i] = p
                    done.append(int(i))
                    break
        if len(done) == n:
            break
        gap -= 0.02
    out = np.zeros((n, 3))
    out[:, :2] = pts
    out[:, 2] = rng.uniform(-0.8, 0.8, n)
    return out
