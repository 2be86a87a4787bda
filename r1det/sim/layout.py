"""Table-top arrangements: where a set of objects stands on the table."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .objects import ObjectGeometry

GAP_M = 0.02
#: Gap (metres) between the footprints of two objects placed side by side on a cluttered table.
TOUCH_GAP_M = (0.0, 0.012)
#: Share of the objects (after the first) a cluttered layout puts against one already placed.
CLUSTER_SHARE = 0.5
#: How far from the robot's line of sight (radians) a clustered object is put in front of the one it
#: touches: near the line of sight, one hides part of the other.
CLUSTER_SPREAD = 0.6


@dataclass(frozen=True)
class TableArea:
    """The trapezoid of the table where object centres go (world x forward, y left; metres): x within ``x``
    and ``|y| <= y_half_near + y_slope * (x - x[0])``, widening away from the robot as the cameras' view does."""

    x: tuple[float, float]
    y_half_near: float
    y_slope: float

    def y_half(self, x: float) -> float:
        return self.y_half_near + self.y_slope * (x - self.x[0])

    def contains(self, p: np.ndarray) -> bool:
        return bool(self.x[0] <= p[0] <= self.x[1] and abs(p[1]) <= self.y_half(float(p[0])))


#: The default area, visible from head and chest at the table's home pose.
NEAR_AREA = TableArea(x=(0.45, 0.74), y_half_near=0.13, y_slope=0.45)


def _touching(p_j: np.ndarray, r: float, rng: np.random.Generator) -> np.ndarray:
    """A point ``r`` metres from ``p_j``, in front of it as the robot (at the origin) sees it: objects are placed
    from the tallest down, so the lower one in front hides the bottom of the taller one, whose top shows."""
    sight = np.arctan2(p_j[1], p_j[0]) + np.pi
    a = sight + rng.uniform(-CLUSTER_SPREAD, CLUSTER_SPREAD)
    return p_j + r * np.array([np.cos(a), np.sin(a)])


def table_layout(geoms: Sequence[ObjectGeometry], rng: np.random.Generator, tries: int = 300,
                 area: TableArea = NEAR_AREA, cluster: bool = False,
                 yaw_range: float = 0.8) -> np.ndarray:
    """Positions and headings for objects on the table.

    Footprints are circles of radius ``max(hx, hy)`` (the object may turn). Objects are placed from
    the tallest down; the taller half draws its x from the far half of the area and the rest from the
    near half (so tall objects hide less of the others); overlapping draws are rejected, and the required gap
    shrinks after a failed round so that a long object list still gets a layout. With ``cluster``, most
    objects after the first are put against one already placed (and so taller), in front of it along the
    robot's line of sight (footprints 0-12 mm apart, within ``CLUSTER_SPREAD`` of the line), so objects touch and
    partly hide each other; the others are drawn as above.

    Args:
        geoms: bounding boxes of the objects (in their table resting frame, world axes).
        rng: random generator (an arrangement is a seed).
        area: where centres go. cluster: objects touch and hide each other.
        yaw_range: headings are drawn within +-``yaw_range`` radians.

    Returns:
        float [N, 3] rows (x, y, yaw): metres, metres, radians. Empty [0, 3] for no objects.
    """
    n = len(geoms)
    if n == 0:
        return np.zeros((0, 3))
    radius = np.array([max(g.half_extents[0], g.half_extents[1]) for g in geoms])
    order = np.argsort([-g.half_extents[2] for g in geoms], kind="stable")
    x_lo_all, x_hi_all = area.x
    x_mid = (x_lo_all + x_hi_all) / 2
    gap = GAP_M
    pts = np.zeros((n, 2))
    for _round in range(40):
        done: list[int] = []
        for rank, i in enumerate(order):
            x_lo, x_hi = (x_mid, x_hi_all) if rank < n // 2 else (x_lo_all, x_mid + 0.05)
            touch = cluster and bool(done) and rng.uniform() < CLUSTER_SHARE
            for t in range(tries):
                if touch and t < tries // 2:
                    j = done[int(rng.integers(len(done)))]
                    p = _touching(pts[j], radius[i] + radius[j] + rng.uniform(*TOUCH_GAP_M), rng)
                    if not area.contains(p):
                        continue
                    need = min(gap, TOUCH_GAP_M[0])
                else:
                    x = rng.uniform(x_lo, x_hi)
                    p = np.array([x, rng.uniform(-area.y_half(x), area.y_half(x))])
                    need = gap
                if not done or bool(np.all(np.hypot(*(pts[done] - p).T) >= radius[done] + radius[i] + need)):
                    pts[i] = p
                    done.append(int(i))
                    break
        if len(done) == n:
            break
        gap -= 0.02
    out = np.zeros((n, 3))
    out[:, :2] = pts
    out[:, 2] = rng.uniform(-yaw_range, yaw_range, n)
    return out
