"""Ground-truth boxes from a per-pixel instance label image."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .frame import GtBox


def boxes_from_labels(label: np.ndarray, names: Sequence[str], min_visible_px: int = 1) -> list[GtBox]:
    """Visible box of every instance present in ``label``.

    Args:
        label: int [H, W] instance index per pixel (-1 = no object).
        names: instance index -> name.
        min_visible_px: instances with fewer pixels are left out.

    Returns:
        one :class:`GtBox` per instance with enough pixels, sorted by name; boxes in pixels with
        ``x1 <= x < x2`` (``x2 = last column + 1``). Empty when no object is visible.
    """
    if label.ndim != 2:
        raise ValueError(f"label must be a 2-D [H, W] array, got shape {label.shape}")
    flat = label.ravel()
    present = flat[flat >= 0]
    if present.size == 0:
        return []
    counts = np.bincount(present)
    out = []
    for k in np.flatnonzero(counts >= min_visible_px):
        mask = label == k
        rows = np.flatnonzero(mask.any(axis=1))
        cols = np.flatnonzero(mask.any(axis=0))
        box = (float(cols[0]), float(rows[0]), float(cols[-1] + 1), float(rows[-1] + 1))
        out.append(GtBox(label=names[int(k)], box=box, visible_px=int(counts[k])))
    return sorted(out, key=lambda b: b.label)
