"""Answers about what the robot sees: the object at the image centre, and where an object is.

Pure functions of boxes, so the manager's answers are testable without a detector.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from r1det.boxes import centre, centres
from r1det.perception.gaze import pick_box


def _check(boxes: np.ndarray, scores: np.ndarray, labels: list[str]) -> tuple[np.ndarray, np.ndarray]:
    boxes = np.asarray(boxes, np.float32).reshape(-1, 4)
    scores = np.asarray(scores, np.float32).reshape(-1)
    if not len(boxes) == len(scores) == len(labels):
        raise ValueError(f"expected as many boxes, scores and labels, got {len(boxes)}, {len(scores)}, {len(labels)}")
    return boxes, scores


def centre_detection(boxes: np.ndarray, scores: np.ndarray, labels: list[str], width: int, height: int,
                     radius: float = 0.2) -> int | None:
    """Index of the most confident box near the image centre, or None.

    A box is near the centre when it contains the image centre or its own centre is within
    ``radius * width`` pixels of it.

    Args:
        boxes: float [N, 4] xyxy pixels (N may be 0); scores: [N]; labels: N names.
        width, height: image size in pixels.
    """
    if width <= 0 or height <= 0 or radius < 0:
        raise ValueError(f"expected a positive image size and radius >= 0, got {width}x{height}, {radius}")
    boxes, scores = _check(boxes, scores, labels)
    cx, cy = (width - 1) / 2, (height - 1) / 2
    mid = centres(boxes)  # [N, 2]
    contains = (boxes[:, 0] <= cx) & (cx <= boxes[:, 2]) & (boxes[:, 1] <= cy) & (cy <= boxes[:, 3])
    close = np.hypot(mid[:, 0] - cx, mid[:, 1] - cy) <= radius * width
    near = np.flatnonzero(contains | close)
    if len(near) == 0:
        return None
    return int(near[np.argmax(scores[near])])


def locate(boxes: np.ndarray, scores: np.ndarray, labels: list[str], label: str, width: int) -> str | None:
    """Where the most confident ``label`` box is: ``"left"``, ``"centre"`` or ``"right"`` third of
    the image (the robot's own left and right: the image is what its head camera sees), or None."""
    if width <= 0:
        raise ValueError(f"width must be positive pixels, got {width}")
    boxes, scores = _check(boxes, scores, labels)
    i = pick_box(boxes, scores, labels, label)
    if i is None:
        return None
    u, _ = centre(boxes[i])
    return "left" if u < width / 3 else "right" if u > 2 * width / 3 else "centre"


def name_at_centre(frames: Sequence[tuple[np.ndarray, np.ndarray, list[str]]], width: int, height: int,
                   radius: float = 0.2) -> str | None:
    """What is at the image centre over a few frames: a vote of :func:`centre_detection` per frame.

    Args:
        frames: (boxes [N, 4] xyxy pixels, scores [N], labels) of each frame, oldest first (N may be 0).
        width, height, radius: as in :func:`centre_detection`.
    Returns:
        The label named in most frames, or None when more frames have nothing near the centre than
        any label; a tie between labels goes to the one with the highest summed score, a tie between a
        label and nothing goes to the label.
    """
    votes: dict[str | None, int] = {}
    weight: dict[str, float] = {}
    for boxes, scores, labels in frames:
        i = centre_detection(boxes, scores, labels, width, height, radius)
        label = None if i is None else labels[i]
        votes[label] = votes.get(label, 0) + 1
        if label is not None:
            weight[label] = weight.get(label, 0.0) + float(np.asarray(scores).reshape(-1)[i])
    if not votes:
        return None
    return max(votes, key=lambda k: (votes[k], k is not None, weight.get(k, 0.0) if k is not None else 0.0))
