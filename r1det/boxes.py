"""Operations on axis-aligned pixel boxes, in numpy: IoU, area, centre, clipping to the image.

A box is ``(x1, y1, x2, y2)`` in 0-based pixels with continuous coordinates: it covers columns
``x1 <= x < x2`` and rows ``y1 <= y < y2``, so ``x2 - x1`` is its width in pixels (the convention of the
simulator's ground truth, the blobber, the detector and torchvision). Arrays of boxes are float
``[N, 4]`` (N may be 0). The detector's tensors use ``torchvision.ops``; everything else uses these.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

BoxLike = Sequence[float] | np.ndarray


def as_boxes(boxes: np.ndarray | Sequence[BoxLike]) -> np.ndarray:
    """``boxes`` as float64 [N, 4] (an empty sequence gives [0, 4]).

    Raises:
        ValueError: when the values do not form N rows of 4.
    """
    a = np.asarray(boxes, dtype=np.float64)
    if a.size == 0:
        return np.zeros((0, 4))
    a = a.reshape(-1, 4) if a.ndim == 1 and a.shape[0] == 4 else a
    if a.ndim != 2 or a.shape[1] != 4:
        raise ValueError(f"boxes are expected to be [N, 4] (x1, y1, x2, y2), got shape {a.shape}")
    return a


def area(boxes: np.ndarray | Sequence[BoxLike]) -> np.ndarray:
    """Area in square pixels [N] (0 for an empty or inverted box)."""
    b = as_boxes(boxes)
    return np.clip(b[:, 2] - b[:, 0], 0.0, None) * np.clip(b[:, 3] - b[:, 1], 0.0, None)


def centres(boxes: np.ndarray | Sequence[BoxLike]) -> np.ndarray:
    """Centres (u, v) in pixels [N, 2]."""
    b = as_boxes(boxes)
    return np.stack([(b[:, 0] + b[:, 2]) / 2, (b[:, 1] + b[:, 3]) / 2], axis=1)


def centre(box: BoxLike) -> tuple[float, float]:
    """Centre (u, v) in pixels of one box."""
    x1, y1, x2, y2 = (float(c) for c in box)
    return (x1 + x2) / 2, (y1 + y2) / 2


def iou(a: np.ndarray | Sequence[BoxLike], b: np.ndarray | Sequence[BoxLike]) -> np.ndarray:
    """Intersection over union of every box of ``a`` [N, 4] with every box of ``b`` [M, 4] -> [N, M].

    Continuous coordinates (area ``(x2 - x1) * (y2 - y1)``, no +1 pixel); 0 where the union is empty.
    """
    a, b = as_boxes(a), as_boxes(b)
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.clip(rb - lt, 0.0, None).prod(axis=2)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def pair_iou(a: BoxLike | None, b: BoxLike | None) -> float:
    """IoU of two single boxes; 0 when either is None (e.g. no blob found)."""
    if a is None or b is None:
        return 0.0
    return float(iou([a], [b])[0, 0])


def clip(boxes: np.ndarray | Sequence[BoxLike], width: int, height: int) -> np.ndarray:
    """Boxes [N, 4] limited to the image ``[0, width] x [0, height]`` (a box outside becomes empty).

    Raises:
        ValueError: for a non-positive image size.
    """
    if width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive, got {width}x{height}")
    b = as_boxes(boxes).copy()
    b[:, 0::2] = np.clip(b[:, 0::2], 0.0, float(width))
    b[:, 1::2] = np.clip(b[:, 1::2], 0.0, float(height))
    return b
