"""Scripted hand-held motions, after the iCubWorld-Transformations sequences.

Each motion is a smooth function of time giving the object's world pose: ``rotation2d`` spins it in
the image plane (about the axis from the robot to the person), ``rotation3d`` turns it about the
vertical and tilts it (out-of-plane views), ``scale`` moves it toward and away from the robot,
``translation`` moves it sideways and up/down, ``mixed`` does all of them at smaller amplitude.
A small hand tremor is always added.
"""
from __future__ import annotations

import mujoco
import numpy as np

MOTIONS: tuple[str, ...] = ("rotation2d", "rotation3d", "scale", "translation", "mixed")


def _axis_quat(axis: tuple[float, float, float], angle: float) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_axisAngle2Quat(q, np.asarray(axis, float), float(angle))
    return q


def _mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mulQuat(q, a, b)
    return q


class HandheldMotion:
    """Pose of a hand-held object over time.

    Args:
        kind: one of :data:`MOTIONS`.
        center: float [3] nominal object position in the world (metres).
        base_quat: float [4] (w, x, y, z) nominal orientation (label toward the robot).
        rng: generator for speeds, phases and directions.
    """

    def __init__(self, kind: str, center: np.ndarray, base_quat: np.ndarray, rng: np.random.Generator) -> None:
        if kind not in MOTIONS:
            raise ValueError(f"unknown motion {kind!r}; expected one of {MOTIONS}")
        self.kind = kind
        self.center = np.asarray(center, float)
        self.base_quat = np.asarray(base_quat, float)
        self.spin = float(rng.choice([-1, 1]) * rng.uniform(0.6, 1.0))  # rad/s
        self.tilt_w = float(rng.uniform(0.5, 0.8))  # rad/s
        self.scale_w = float(2 * np.pi / rng.uniform(4.0, 6.0))
        self.trans_w = np.array([2 * np.pi / rng.uniform(3.5, 5.0), 2 * np.pi / rng.uniform(2.5, 4.0)])
        self.phase = rng.uniform(0, 2 * np.pi, 6)
        self.tremor_w = rng.uniform(3.0, 7.0, 3)

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Object position [3] (metres) and orientation quaternion [4] at time ``t`` seconds."""
        k, ph = self.kind, self.phase
        amp = 0.6 if k == "mixed" else 1.0
        pos = self.center + 0.004 * np.sin(self.tremor_w * t + ph[:3])
        rot = np.array([1.0, 0, 0, 0])
        if k in ("rotation2d", "mixed"):
            rot = _mul(_axis_quat((1, 0, 0), amp * self.spin * t + (0.0 if k == "rotation2d" else ph[3])), rot)
        if k in ("rotation3d", "mixed"):
            rot = _mul(_axis_quat((0, 0, 1), amp * self.spin * t), rot)
            rot = _mul(_axis_quat((0, 1, 0), 0.45 * amp * np.sin(self.tilt_w * t + ph[4])), rot)
        if k in ("scale", "mixed"):
            pos = pos + np.array([0.12 * amp * np.sin(self.scale_w * t + ph[5]), 0, 0])
        if k in ("translation", "mixed"):
            pos = pos + np.array([0, 0.12 * amp * np.sin(self.trans_w[0] * t + ph[0]),
                                  0.06 * amp * np.sin(self.trans_w[1] * t + ph[1])])
        return pos, _mul(rot, self.base_quat)
