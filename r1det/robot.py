"""Facts about the R1 robot that several parts share: its joints (names, parts, limits) and cameras.

The simulator (:mod:`r1det.sim`), the sim module (which joints each command port accepts) and the gaze
(neck limits, joint names, field of view) read them here. ``sim/r1.xml`` states the same joints and
ranges for MuJoCo; ``tests/test_robot.py`` fails when the two disagree.

Why a Python table and not a reader of the MJCF: the gaze and the modules must know the robot without
MuJoCo (a real R1 has the same joints and no MJCF is loaded there), the MJCF is one model of the robot,
not its definition, and a constant is readable where it is used. The cost is the duplicate in
``r1.xml``, which the test keeps equal.

Units: prismatic joints in metres, revolute joints in radians (:attr:`Joint.limits`); :attr:`Joint.range`
is the range as ``r1.xml`` writes it (metres, or degrees for revolute joints).
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Joint:
    """One joint of R1.

    Attributes:
        name: joint (and actuator) name, as on the bus (``Joints`` messages) and in ``r1.xml``.
        part: ``"torso"`` or ``"head"``: the command port that moves it (``/r1sim/<part>/cmd:i``).
        prismatic: True for a linear joint (metres), False for a revolute one (radians).
        range: (lower, upper) as ``r1.xml`` writes it: metres, or degrees for a revolute joint.
    """

    name: str
    part: str
    prismatic: bool
    range: tuple[float, float]

    @property
    def limits(self) -> tuple[float, float]:
        """(lower, upper) in SI units: metres or radians."""
        lo, hi = self.range
        return (lo, hi) if self.prismatic else (math.radians(lo), math.radians(hi))


#: The joints, in the order of the simulator's ``Joints`` messages.
JOINTS: tuple[Joint, ...] = (
    Joint("torso_heave", "torso", True, (0.0, 0.17)),
    Joint("torso_roll", "torso", False, (-30.0, 30.0)),
    Joint("torso_pitch", "torso", False, (-30.0, 30.0)),
    Joint("torso_yaw", "torso", False, (-60.0, 60.0)),
    Joint("neck_pitch", "head", False, (-30.0, 50.0)),   # positive looks down
    Joint("neck_yaw", "head", False, (-80.0, 80.0)),     # positive looks left
)
JOINT: dict[str, Joint] = {j.name: j for j in JOINTS}
JOINT_NAMES: tuple[str, ...] = tuple(j.name for j in JOINTS)
#: Joints moved by the head and by the torso command port.
HEAD_JOINTS: tuple[str, ...] = tuple(j.name for j in JOINTS if j.part == "head")
TORSO_JOINTS: tuple[str, ...] = tuple(j.name for j in JOINTS if j.part == "torso")
#: The two head joints by role, for the gaze.
NECK_PITCH, NECK_YAW = "neck_pitch", "neck_yaw"

#: Camera names (the head RGB-D camera between the eyes, the chest camera looking at the table).
CAMERAS: tuple[str, ...] = ("head", "torso")
#: Horizontal field of view of the cameras in degrees (the simulator keeps it at every image size).
CAMERA_HFOV_DEG: float = 58.0
