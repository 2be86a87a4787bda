"""The single-object trackers of OpenCV (opencv-contrib) behind one small interface, in xyxy pixel boxes.

OpenCV has two tracker APIs: ``cv2.Tracker*`` (CSRT, KCF, MIL; ``init`` returns None and boxes are
integer ``(x, y, w, h)``) and ``cv2.legacy.Tracker*`` (also MOSSE, MedianFlow, Boosting, TLD; ``init``
returns a bool and boxes are float). :class:`CvTrack` hides the difference. Frames are RGB uint8
[H, W, 3], as on the bus; OpenCV gets them as BGR.

Not offered: ``TrackerNano``, ``TrackerVit`` and ``TrackerDaSiamRPN`` need network model files (ONNX)
that are not shipped, and ``cv2.legacy.MultiTracker`` only says whether *all* its trackers succeeded,
while the annotation tracker must know which track failed (it keeps one :class:`CvTrack` per box).
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

#: algorithm name -> (API namespace, factory name); the new API first where both have it
_FACTORIES: dict[str, tuple[str, str]] = {
    "csrt": ("cv2", "TrackerCSRT"),
    "kcf": ("cv2", "TrackerKCF"),
    "mil": ("cv2", "TrackerMIL"),
    "mosse": ("legacy", "TrackerMOSSE"),
    "medianflow": ("legacy", "TrackerMedianFlow"),
    "boosting": ("legacy", "TrackerBoosting"),
    "tld": ("legacy", "TrackerTLD"),
}
#: every algorithm name this file knows (those of this OpenCV build: :func:`available_algorithms`)
ALGORITHMS: tuple[str, ...] = tuple(_FACTORIES)


def _factory(name: str) -> Callable[[], Any] | None:
    import cv2

    space, cls = _FACTORIES[name]
    ns = cv2 if space == "cv2" else getattr(cv2, "legacy", None)
    obj = getattr(ns, cls, None) if ns is not None else None
    return getattr(obj, "create", None) if obj is not None else None


def available_algorithms() -> list[str]:
    """The algorithms of :data:`ALGORITHMS` that this OpenCV build provides."""
    return [n for n in ALGORITHMS if _factory(n) is not None]


class CvTrack:
    """One OpenCV tracker following one box.

    Args:
        algorithm: one of :func:`available_algorithms` (``csrt``, ``kcf``, ...).

    Raises:
        ValueError: for an algorithm this build does not have.
    """

    def __init__(self, algorithm: str) -> None:
        make = _factory(algorithm) if algorithm in _FACTORIES else None
        if make is None:
            raise ValueError(f"tracker algorithm {algorithm!r} is not available; "
                             f"this OpenCV build has: {', '.join(available_algorithms())}")
        self.algorithm = algorithm
        self._tracker = make()
        self._legacy = _FACTORIES[algorithm][0] == "legacy"

    @staticmethod
    def _bgr(image: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(np.asarray(image)[:, :, ::-1])

    def init(self, image: np.ndarray, box: np.ndarray) -> bool:
        """Start on ``box`` (x1, y1, x2, y2 pixels) of ``image`` (RGB uint8 [H, W, 3]); False if refused."""
        x1, y1, x2, y2 = (float(v) for v in box)
        if self._legacy:
            return bool(self._tracker.init(self._bgr(image), (x1, y1, x2 - x1, y2 - y1)))
        rect = (int(round(x1)), int(round(y1)), max(1, int(round(x2 - x1))), max(1, int(round(y2 - y1))))
        ok = self._tracker.init(self._bgr(image), rect)
        return ok is None or bool(ok)

    def update(self, image: np.ndarray) -> tuple[bool, np.ndarray]:
        """Track into ``image`` (RGB uint8 [H, W, 3]): (found, box float64 [4] x1, y1, x2, y2 pixels)."""
        ok, (x, y, w, h) = self._tracker.update(self._bgr(image))
        return bool(ok), np.array([x, y, x + w, y + h], np.float64)
