"""Answers about what the robot sees: the object the person shows, and where an object is.

"What is this" names the detection lying on the closest depth blob (the object in the person's hand,
which the gaze follows: :func:`blob_detection`), or, with no blob, the one at the image centre
(:func:`centre_detection`); :func:`name_shown` votes either over a few frames. Pure functions of boxes,
so the manager's answers are testable without a detector.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from r1det.boxes import area, as_boxes, centre, centres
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


Frame = tuple[np.ndarray, np.ndarray, list[str]]  # boxes [N, 4] xyxy pixels, scores [N], labels (N names)

#: a detection lies on the blob when at least this fraction of its area is inside the blob box (see
#: :func:`on_blob`); measured with ``r1det bench naming`` (docs/manager.md)
MIN_BLOB_OVERLAP = 0.5


def on_blob(boxes: np.ndarray, blob: np.ndarray) -> np.ndarray:
    """Fraction of each of ``boxes`` [N, 4] inside the box ``blob`` [4] (intersection over the box's own
    area) -> [N]; 0 for an empty box.

    A blob box spans the object and some of the hand holding it, a detection the object alone, so a right
    detection lies inside the blob (1) whatever their sizes, while a box much larger than the blob (the
    table, a false whole-image box) has only a small part on it; a detection somewhat larger than a blob
    that caught only the object's near face still has most of its area on it.
    """
    b = as_boxes(boxes)
    one = as_boxes(blob)[0]
    lt = np.maximum(b[:, :2], one[:2])
    rb = np.minimum(b[:, 2:], one[2:])
    inter = np.clip(rb - lt, 0.0, None).prod(axis=1)
    own = area(b)
    return np.where(own > 0, inter / np.where(own > 0, own, 1.0), 0.0)


def blob_detection(boxes: np.ndarray, scores: np.ndarray, labels: list[str], blob: np.ndarray,
                   min_overlap: float = MIN_BLOB_OVERLAP) -> int | None:
    """Index of the most confident detection on the blob box, or None.

    A detection is on the blob when at least ``min_overlap`` of its area is inside it (:func:`on_blob`); the
    detector's per-class NMS leaves one box per class on an object, so several labels may lie on it, and
    the most confident one names it (as the centre rule does).

    Args:
        boxes: float [N, 4] xyxy pixels (N may be 0); scores: [N]; labels: N names.
        blob: [4] xyxy pixels, the closest depth blob (``/blobExtractor/roi:o``) in the same image.
    """
    if not 0 <= min_overlap <= 1:
        raise ValueError(f"min_overlap must be in [0, 1], got {min_overlap}")
    boxes, scores = _check(boxes, scores, labels)
    on = np.flatnonzero(on_blob(boxes, np.asarray(blob, np.float32)) >= max(min_overlap, 1e-9))
    if len(on) == 0:
        return None
    return int(on[np.argmax(scores[on])])


def _vote(frames: Sequence[Frame], pick: Callable[[int, Frame], int | None]) -> str | None:
    """The label picked in most frames (``pick(k, frame)`` -> a box index or None: nothing), or None when
    more frames picked nothing than any label; a tie between labels goes to the one with the highest summed
    score, a tie between a label and nothing goes to the label."""
    votes: dict[str | None, int] = {}
    weight: dict[str, float] = {}
    for k, (boxes, scores, labels) in enumerate(frames):
        i = pick(k, (boxes, scores, labels))
        label = None if i is None else labels[i]
        votes[label] = votes.get(label, 0) + 1
        if label is not None:
            weight[label] = weight.get(label, 0.0) + float(np.asarray(scores).reshape(-1)[i])
    if not votes:
        return None
    return max(votes, key=lambda k: (votes[k], k is not None, weight.get(k, 0.0) if k is not None else 0.0))


def name_at_centre(frames: Sequence[Frame], width: int, height: int, radius: float = 0.2) -> str | None:
    """What is at the image centre over a few frames: a vote of :func:`centre_detection` per frame.

    Args:
        frames: (boxes [N, 4] xyxy pixels, scores [N], labels) of each frame, oldest first (N may be 0).
        width, height, radius: as in :func:`centre_detection`.
    Returns:
        The label named in most frames, or None when more frames have nothing near the centre than
        any label; a tie between labels goes to the one with the highest summed score, a tie between a
        label and nothing goes to the label.
    """
    return _vote(frames, lambda _, f: centre_detection(*f, width, height, radius))


def name_shown(frames: Sequence[Frame], blobs: Sequence[np.ndarray | None], width: int, height: int,
               radius: float = 0.2, min_overlap: float = MIN_BLOB_OVERLAP) -> str | None:
    """What the person shows, over a few frames: per frame the most confident detection on that frame's
    blob box (:func:`blob_detection`), or the centre rule (:func:`centre_detection`) for a frame without a
    blob box (None); then the vote of :func:`name_at_centre`.

    Args:
        frames: as in :func:`name_at_centre`, oldest first.
        blobs: one blob box [4] xyxy pixels (in the frame's image) or None per frame; all None gives
            exactly :func:`name_at_centre`.
    """
    if len(blobs) != len(frames):
        raise ValueError(f"expected one blob (or None) per frame, got {len(blobs)} for {len(frames)} frames")

    def pick(k: int, f: Frame) -> int | None:
        blob = blobs[k]
        if blob is None:
            return centre_detection(*f, width, height, radius)
        return blob_detection(*f, blob, min_overlap)

    return _vote(frames, pick)
