"""Gaze geometry: where a pixel is, as neck angles, and the proportional controller that centres it.

Conventions of the R1 head (checked against the simulator, see ``tests/perception/test_gaze.py``):
``neck_pitch`` positive looks *down*, ``neck_yaw`` positive looks *left*. A pinhole camera with the
principal point at the image centre maps a pixel ``(u, v)`` to the angles ``atan((u - cx) / fx)``
right of and ``atan((v - cy) / fy)`` below the optical axis, so a target right of centre needs a
*smaller* yaw and a target below centre needs a *larger* pitch.

The controller is a visual servo on the angle error: the new target is the head pose *at the frame the
box came from* plus ``gain`` times the error. Using the pose of that frame (not the latest one) keeps the
loop from counting an error twice while the head is still moving (:class:`PoseHistory` pairs each box
with that pose by frame seq). Errors inside the dead band give no command, so the head rests when the
object is near the centre instead of dithering.
"""
from __future__ import annotations

import dataclasses
import math
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from r1det.bus.seqjoin import SeqJoin
from r1det.robot import CAMERA_HFOV_DEG, JOINT, NECK_PITCH, NECK_YAW


@dataclass(frozen=True)
class HeadPose:
    """Neck angles in radians: pitch (positive: down), yaw (positive: left)."""

    pitch: float
    yaw: float

    def as_joints(self) -> dict[str, float]:
        """Joint name -> radians, as in a ``Joints`` message."""
        return {NECK_PITCH: self.pitch, NECK_YAW: self.yaw}

    @classmethod
    def from_joints(cls, joints: Mapping[str, float]) -> HeadPose | None:
        """The head pose in a joint name -> radians mapping, or None when it lacks a neck joint."""
        if NECK_PITCH not in joints or NECK_YAW not in joints:
            return None
        return cls(float(joints[NECK_PITCH]), float(joints[NECK_YAW]))

    def distance(self, other: HeadPose) -> float:
        """Largest of the two angle differences, radians."""
        return max(abs(self.pitch - other.pitch), abs(self.yaw - other.yaw))


@dataclass(frozen=True)
class GazeConfig:
    """Camera intrinsics, controller gains and neck limits.

    Attributes:
        width, height: image size in pixels (:meth:`for_image` adapts the config to another size).
        hfov_deg: horizontal field of view in degrees; gives ``fx = (width / 2) / tan(hfov / 2)``.
        fx: focal length in pixels (0: from ``hfov_deg``); square pixels, so ``fy = fx``.
        gain: fraction of the angle error corrected per command (0 < gain <= 1).
        dead_band_deg: no command while both angle errors are below this, degrees.
        max_step_deg: largest change of one command per joint, degrees (keeps motion smooth).
        pitch_limits_deg, yaw_limits_deg: (low, high) neck limits in degrees (R1's, from
            :mod:`r1det.robot`: −30…+50, ±80).
    """

    width: int = 320
    height: int = 240
    hfov_deg: float = CAMERA_HFOV_DEG
    fx: float = 0.0
    gain: float = 0.6
    dead_band_deg: float = 1.5
    max_step_deg: float = 15.0
    pitch_limits_deg: tuple[float, float] = JOINT[NECK_PITCH].range
    yaw_limits_deg: tuple[float, float] = JOINT[NECK_YAW].range

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        if not 10.0 <= self.hfov_deg <= 150.0:
            raise ValueError(f"hfov_deg must be within 10..150 degrees, got {self.hfov_deg}")
        if self.fx < 0:
            raise ValueError(f"fx must be >= 0 pixels (0: from hfov_deg), got {self.fx}")
        if not 0 < self.gain <= 1:
            raise ValueError(f"gain must be in (0, 1], got {self.gain}")
        if self.dead_band_deg < 0 or self.max_step_deg <= 0:
            raise ValueError("dead_band_deg must be >= 0 and max_step_deg > 0")
        for name in ("pitch_limits_deg", "yaw_limits_deg"):
            lims = getattr(self, name)
            if len(lims) != 2 or not lims[0] < lims[1]:
                raise ValueError(f"{name} must be (low, high) with low < high, got {lims}")

    @property
    def focal(self) -> float:
        """Focal length in pixels."""
        return self.fx if self.fx > 0 else focal_from_hfov(self.width, self.hfov_deg)

    def for_image(self, size: tuple[int, int] | None) -> GazeConfig:
        """This config for images of ``size`` = (width, height) pixels of the same camera (a set ``fx``
        scales with the width); itself when ``size`` is None (not known) or already its size."""
        if size is None or size == (self.width, self.height):
            return self
        w, h = size
        return dataclasses.replace(self, width=w, height=h, fx=self.fx * w / self.width)


def focal_from_hfov(width: int, hfov_deg: float) -> float:
    """Pinhole focal length in pixels of an image ``width`` pixels wide seeing ``hfov_deg`` degrees."""
    if width <= 0 or not 0 < hfov_deg < 180:
        raise ValueError(f"expected width > 0 and 0 < hfov_deg < 180, got {width}, {hfov_deg}")
    return (width / 2) / math.tan(math.radians(hfov_deg) / 2)


def pixel_to_angle_error(u: float, v: float, cfg: GazeConfig) -> HeadPose:
    """Angle change (radians) that would bring pixel (u, v) onto the image centre.

    ``cx = (width - 1) / 2`` as 0-based pixel centres; returns ``HeadPose(pitch, yaw)`` deltas:
    pitch = ``atan((v - cy) / f)``, yaw = ``-atan((u - cx) / f)``.
    """
    f = cfg.focal
    cx, cy = (cfg.width - 1) / 2, (cfg.height - 1) / 2
    return HeadPose(pitch=math.atan((v - cy) / f), yaw=-math.atan((u - cx) / f))


def clamp_pose(pose: HeadPose, cfg: GazeConfig) -> HeadPose:
    """``pose`` inside the neck limits."""
    (p0, p1), (y0, y1) = np.radians(cfg.pitch_limits_deg), np.radians(cfg.yaw_limits_deg)
    return HeadPose(pitch=float(np.clip(pose.pitch, p0, p1)), yaw=float(np.clip(pose.yaw, y0, y1)))


def servo_target(u: float, v: float, pose: HeadPose, cfg: GazeConfig) -> HeadPose | None:
    """Next head target that moves pixel (u, v) toward the centre, or None inside the dead band.

    Args:
        u, v: target pixel (e.g. a box centre) in the frame taken at head pose ``pose``.
        pose: neck angles (radians) when that frame was taken.
    Returns:
        ``pose + gain * error``, each joint's step capped at ``max_step_deg``, clamped to the limits.
    """
    err = pixel_to_angle_error(u, v, cfg)
    band = math.radians(cfg.dead_band_deg)
    if abs(err.pitch) < band and abs(err.yaw) < band:
        return None
    cap = math.radians(cfg.max_step_deg)
    step = [float(np.clip(cfg.gain * e, -cap, cap)) for e in (err.pitch, err.yaw)]
    return clamp_pose(HeadPose(pose.pitch + step[0], pose.yaw + step[1]), cfg)


def scan_pose(t: float, home: HeadPose, cfg: GazeConfig, yaw_amplitude_deg: float = 40.0,
              pitch_amplitude_deg: float = 8.0, period_s: float = 16.0) -> HeadPose:
    """Look-around scan at time ``t`` seconds since it started: a slow sweep about ``home``.

    Yaw follows ``A sin(2πt/T)``, pitch ``B sin(4πt/T)`` (a figure-of-eight, so the lower and upper
    views are both visited); starts at ``home`` with no jump. Clamped to the limits.
    """
    if period_s <= 0:
        raise ValueError(f"period_s must be positive, got {period_s}")
    phase = 2 * math.pi * t / period_s
    return clamp_pose(HeadPose(home.pitch + math.radians(pitch_amplitude_deg) * math.sin(2 * phase),
                               home.yaw + math.radians(yaw_amplitude_deg) * math.sin(phase)), cfg)


def pick_box(boxes: np.ndarray, scores: np.ndarray, labels: list[str], label: str | None = None) -> int | None:
    """Index of the most confident box (with ``label`` if given), or None when there is none.

    Args:
        boxes: float [N, 4] xyxy pixels (N may be 0); scores: [N]; labels: N names.
    """
    boxes = np.asarray(boxes, np.float32).reshape(-1, 4)
    scores = np.asarray(scores, np.float32).reshape(-1)
    if not len(boxes) == len(scores) == len(labels):
        raise ValueError(f"expected as many boxes, scores and labels, got {len(boxes)}, {len(scores)}, {len(labels)}")
    idx = [i for i, name in enumerate(labels) if label is None or name == label]
    if not idx:
        return None
    return max(idx, key=lambda i: float(scores[i]))


class PoseHistory:
    """The head pose of each camera frame, for the boxes measured on those frames.

    Each box source (the blob, the detector) has its own :class:`~r1det.bus.SeqJoin` of poses and
    boxes by frame seq, so that after a change of mode the detector's boxes, which lag more than the
    blob's, still find the poses of their frames. Thread-safe: poses come in on the joints port's thread.

    Args:
        sources: the box sources, e.g. ``("blob", "dets")``.
        capacity: poses kept per source, in frames (120: 4 s at 30 frames/s, more than any box latency).
    Attributes:
        latest: the last pose added (None before the first).
    """

    def __init__(self, sources: Sequence[str], capacity: int = 120) -> None:
        self._joins = {str(s): SeqJoin(("pose", "box"), capacity) for s in sources}
        self._latest_used = dict.fromkeys(self._joins, 0)
        self._lock = threading.Lock()
        self.latest: HeadPose | None = None

    def add(self, seq: int, pose: HeadPose) -> None:
        """The head pose read with frame ``seq``."""
        self.latest = pose
        for join in self._joins.values():
            join.put("pose", seq, pose)

    def pose_of(self, source: str, seq: int) -> HeadPose | None:
        """Pose of frame ``seq``, on which a box of ``source`` was measured; the latest pose when that
        frame's pose is not kept (not arrived yet, or too old), None before the first pose."""
        match = self._joins[source].put("box", seq, None)
        if match is not None:
            return match[0]
        with self._lock:
            self._latest_used[source] += 1
        return self.latest

    def stats(self) -> dict[str, Any]:
        """Per source: ``latest_used`` (boxes given the latest pose instead of their frame's) and ``join``
        (the :meth:`SeqJoin.stats` of its poses and boxes)."""
        with self._lock:
            used = dict(self._latest_used)
        return {s: {"latest_used": used[s], "join": j.stats()} for s, j in self._joins.items()}
