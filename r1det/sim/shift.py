"""The table top's domain shift: what makes a table seen by the robot unlike the object shown in hand.

The paper's before-refinement detector does poorly on the table (14-58 % mAP over its groups) because the
table differs from the hand-held teaching in ways any real table does. Each such difference is a
*factor* of its own, switched on by name (``SimConfig.table_shift``, or ``scene_table(shift=...)``) and
drawn from the scene's seed, so arrangement A and B of a group differ in each of them but the room (one
room per table: the paper's two sequences of a group are on the same table):

========== ==================================================================================================
viewpoint  the objects stand 0.55-0.9 m from the head camera, which looks down on them from above; in hand
           they were 0.5-0.7 m away and seen from the front (:data:`FAR_AREA`)
poses      objects lie on their side, stand upside down or face down, and face any way: poses the
           teacher's hand never showed (:func:`table_pose`)
clutter    objects touch and partly hide each other (clustered layout), and 1-2 distractors that are
           not test objects share the table: pre-training instances, half of them look-alikes of a
           category on the table (:func:`pick_distractors`)
room       the light's colour, intensity and direction, the table surface and the walls' colours
           (:mod:`r1det.sim.room`)
camera     what a moving head's camera adds: motion blur from the camera's angular velocity, sensor
           noise, auto-exposure that lags behind the view (:mod:`r1det.sim.camera_effects`)
========== ==================================================================================================

None of them corrupts an image in a way no camera would. With no factor on, a table scene is the one of
earlier releases (same layout for the same seed), which the off-line stage's pre-training data uses.
The hand-held scenes never change.
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from .catalog import Catalog, ObjectInstance
from .layout import NEAR_AREA, TableArea

#: The factors, in the order the ablation reports them.
SHIFT_FACTORS: tuple[str, ...] = ("viewpoint", "poses", "clutter", "room", "camera")

#: Where object centres go with the viewpoint factor on: the far part of the table (x up to 0.95 m), so the
#: head camera (at x 0.14 m, z 1.07 m at the home pose) sees them from 0.55-0.9 m, looking down 21-36 degrees.
FAR_AREA = TableArea(x=(0.56, 0.94), y_half_near=0.18, y_slope=0.5)
#: Neck pitch (radians) that centres :data:`FAR_AREA` in the head camera at the scene start.
FAR_NECK_PITCH = 0.46

#: Distractors on a cluttered table: how many (inclusive range), and the share that are look-alikes.
DISTRACTORS = (1, 2)
LOOKALIKE_SHARE = 0.5

#: Stable resting poses per category besides upright: "side" (lying on its side), "upside_down",
#: "face_down" (flat objects). A rotation about the vertical follows every pose.
_POSES: dict[str, tuple[str, ...]] = {
    "mug": ("upright", "side", "upside_down"),
    "cup": ("upright", "side", "upside_down"),
    "sodacan": ("upright", "side", "upside_down"),
    "bottle": ("upright", "side"),
    "sprayer": ("upright", "side"),
    "flower": ("upright", "side"),
    "toy": ("upright", "side"),
    "book": ("face_up", "face_down"),
    "wallet": ("face_up", "face_down"),
    "badge": ("face_up", "face_down"),
    "phone": ("face_up", "face_down"),
}
#: Probability that an object keeps the pose it is taught in (upright, or face up for flat objects).
KEEP_TAUGHT_POSE = 0.75

_RX90 = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # lying on its side: local +z -> world -y
_RX180 = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])  # upside down / face down
_TILT: dict[str, np.ndarray] = {"upright": np.eye(3), "face_up": np.eye(3), "side": _RX90,
                                "upside_down": _RX180, "face_down": _RX180}


def check_factors(factors: Iterable[str]) -> tuple[str, ...]:
    """``factors`` as a tuple in :data:`SHIFT_FACTORS` order; raises ValueError naming an unknown one."""
    given = tuple(factors)
    unknown = sorted(set(given) - set(SHIFT_FACTORS))
    if unknown:
        raise ValueError(f"unknown table shift factor(s) {', '.join(unknown)}; known: {', '.join(SHIFT_FACTORS)}")
    return tuple(f for f in SHIFT_FACTORS if f in given)


def poses_of(category: str) -> tuple[str, ...]:
    """The resting poses of a category (the first one is the taught pose)."""
    return _POSES.get(category, ("upright",))


def table_pose(category: str, rng: np.random.Generator) -> tuple[str, np.ndarray]:
    """A stable resting pose for an object of ``category``, before its rotation about the vertical.

    Returns:
        (pose name, rotation float [3, 3] of the object's local frame, applied before the flat objects' own
        lying rotation and the heading).
    """
    poses = poses_of(category)
    if len(poses) == 1 or rng.uniform() < KEEP_TAUGHT_POSE:
        name = poses[0]
    else:
        name = poses[1 + int(rng.integers(len(poses) - 1))]
    return name, _TILT[name]


def rotated_half_extents(rot: np.ndarray, half_extents: Sequence[float]) -> np.ndarray:
    """Half sizes (metres, world axes) of the box ``half_extents`` turned by ``rot`` float [3, 3]."""
    return np.abs(np.asarray(rot, float)) @ np.asarray(half_extents, float)


def pick_distractors(catalog: Catalog, objects: Sequence[str], rng: np.random.Generator) -> list[str]:
    """Pre-training instances to put beside ``objects``: as many as :data:`DISTRACTORS` allows, about half of them
    of a category on the table.

    Returns:
        instance names, none of them a test object or in ``objects``.
    """
    on_table = {catalog.get(n).category for n in objects}
    pool: list[ObjectInstance] = [i for i in catalog.pretrain if i.name not in set(objects)]
    alike = [i for i in pool if i.category in on_table]
    other = [i for i in pool if i.category not in on_table]
    n = int(rng.integers(DISTRACTORS[0], DISTRACTORS[1] + 1))
    out: list[str] = []
    for _ in range(n):
        source = alike if (alike and rng.uniform() < LOOKALIKE_SHARE) or not other else other
        out.append(source.pop(int(rng.integers(len(source)))).name)
    return out


def neck_pitch_for(factors: Sequence[str]) -> float | None:
    """The scene's home neck pitch with the viewpoint factor on, else None (the default home pose)."""
    return FAR_NECK_PITCH if "viewpoint" in factors else None


def area_for(factors: Sequence[str]) -> TableArea:
    """Where object centres go for these factors."""
    return FAR_AREA if "viewpoint" in factors else NEAR_AREA
