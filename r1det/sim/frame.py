"""What ``Simulator.render`` returns: images, depth and ground truth of one instant."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class GtBox:
    """Visible ground-truth box of one object instance.

    Attributes:
        label: instance name, e.g. ``"mug_3"``.
        box: ``(x1, y1, x2, y2)`` in 0-based pixels; the box covers pixel columns ``x1 <= x < x2`` and
            rows ``y1 <= y < y2`` (so ``x2 - x1`` is the width in pixels, as torchvision boxes).
        visible_px: number of pixels where the object is visible (occlusion-aware).
    """

    label: str
    box: tuple[float, float, float, float]
    visible_px: int


@dataclass(frozen=True)
class CameraFrame:
    """One camera's images.

    Attributes:
        rgb: uint8 [H, W, 3] colour image.
        depth: float32 [H, W] distance along the optical axis in metres (0 where nothing was hit).
        gt: visible boxes of the scene's catalog objects (the person's hand is never part of a box).
    """

    rgb: np.ndarray
    depth: np.ndarray
    gt: list[GtBox] = field(default_factory=list)


@dataclass(frozen=True)
class SimFrame:
    """One simulated instant.

    Attributes:
        seq: frame counter, +1 per ``render`` call.
        stamp: simulation time in seconds.
        cameras: camera name ("head", "torso") -> its images.
        joints: joint name -> position (metres for torso_heave, radians otherwise).
    """

    seq: int
    stamp: float
    cameras: dict[str, CameraFrame]
    joints: dict[str, float]
