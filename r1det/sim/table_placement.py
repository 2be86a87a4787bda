"""Where each object of a table-top scene goes: its resting pose, its height on the table and its place in the
layout, as mocap positions and orientations (what :meth:`r1det.sim.Simulator.scene_table` applies)."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from .catalog import Catalog
from .layout import table_layout
from .objects import FLAT_CATEGORIES, ObjectGeometry
from .shift import area_for, rotated_half_extents, table_pose
from .world import TABLE_TOP_Z, World

#: A flat object lying on the table: face (+z) up, +y away from the robot.
R_FLAT_TABLE = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def mat2quat(r: np.ndarray) -> np.ndarray:
    """[3, 3] rotation matrix -> [4] quaternion (w, x, y, z), MuJoCo's convention."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(r, float).ravel())
    return q


def yaw_quat(yaw: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation by ``yaw`` radians about the vertical."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


@dataclass(frozen=True)
class Placement:
    """One object on the table: position [3] (metres, world frame) and quat [4] of its mocap body, and the
    name of its resting pose ("upright", "side", "face_down", ...)."""

    position: np.ndarray
    quat: np.ndarray
    pose: str


def place_on_table(world: World, catalog: Catalog, names: Sequence[str], factors: tuple[str, ...],
                   layout_rng: np.random.Generator, pose_rng: np.random.Generator) -> dict[str, Placement]:
    """Placements of ``names`` on the table top, with the shift ``factors`` that change them on.

    poses: any stable resting pose and any heading (else taught pose, heading within +-0.8 rad); viewpoint:
    the far area of the table; clutter: a clustered layout. Each random choice draws from its own stream
    (``layout_rng``: where; ``pose_rng``: how it lies), so switching one factor leaves the others' draws.
    """
    rots: list[np.ndarray] = []
    poses: list[str] = []
    for n in names:
        category = catalog.get(n).category
        base = R_FLAT_TABLE if category in FLAT_CATEGORIES else np.eye(3)
        pose, tilt = (table_pose(category, pose_rng) if "poses" in factors
                      else ("face_up" if category in FLAT_CATEGORIES else "upright", np.eye(3)))
        poses.append(pose)
        rots.append(base @ tilt)
    half = [rotated_half_extents(r, world.geometry[n].half_extents) for n, r in zip(names, rots)]
    # resting height: the box's half height on the plain table (as earlier releases); with the poses
    # factor the lowest corner of the object's geoms, since a lying mug rests on its body, not on its box
    rest = [float(-(world.object_corners[n] @ r.T)[:, 2].min()) if "poses" in factors else float(h[2])
            for n, r, h in zip(names, rots, half)]
    layout = table_layout([ObjectGeometry((float(h[0]), float(h[1]), float(h[2]))) for h in half], layout_rng,
                          area=area_for(factors), cluster="clutter" in factors,
                          yaw_range=np.pi if "poses" in factors else 0.8)
    out: dict[str, Placement] = {}
    for n, r, z, pose, (x, y, yaw) in zip(names, rots, rest, poses, layout):
        q = np.zeros(4)
        mujoco.mju_mulQuat(q, yaw_quat(yaw), mat2quat(r))
        out[n] = Placement(np.array([x, y, TABLE_TOP_Z + z + 0.0005]), q, pose)
    return out
