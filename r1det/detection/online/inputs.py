"""Checks of what callers give the on-line detector: class labels, images and boxes (ValueError with the reason)."""

from __future__ import annotations

import numpy as np
import torch

__all__ = ["check_label", "check_image", "parse_boxes"]


def check_label(label: object) -> str:
    if not isinstance(label, str) or not label.strip():
        raise ValueError(f"a class label is expected to be a non-empty string, got {label!r}")
    return label


def check_image(image: object, index: int) -> np.ndarray:
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(
            f"image {index} is expected to be a uint8 numpy array [H, W, 3], got "
            f"{getattr(image, 'dtype', type(image).__name__)} {getattr(image, 'shape', '')}"
        )
    return image


def parse_boxes(boxes: object, where: str) -> torch.Tensor:
    """A box [4] or boxes [G, 4] (lists, numpy or torch) -> float32 Tensor[G, 4], validated."""
    try:
        t = torch.as_tensor(np.asarray(boxes.detach().cpu() if isinstance(boxes, torch.Tensor) else boxes,
                                       dtype=np.float32))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: boxes are expected to be numbers [4] or [G, 4], got {boxes!r}") from exc
    if t.ndim == 1 and t.numel() in (0, 4):
        t = t.reshape(-1, 4)
    if t.ndim != 2 or t.shape[1] != 4:
        raise ValueError(f"{where}: boxes are expected as [4] or [G, 4] (x1, y1, x2, y2), got shape {tuple(t.shape)}")
    if not bool(torch.isfinite(t).all()) or bool(((t[:, 2] <= t[:, 0]) | (t[:, 3] <= t[:, 1])).any()):
        raise ValueError(f"{where}: boxes are expected to be finite with x2 > x1 and y2 > y1, got {t.tolist()}")
    return t
