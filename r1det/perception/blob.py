"""The closest depth blob → a bounding box: automatic ground truth for a hand-held object.

As in the original pipeline (dispBlobber / the "automatic ground-truth extractor"), the person holds
the object out towards the robot, so the object (with the hand) is the closest thing to the camera.
Steps: keep pixels within the depth window; take the nearest valid depth ``d0`` (a low percentile, robust
to single-pixel noise); keep pixels closer than ``d0 + depth_margin``; clean with a morphological
opening; pick the connected component that holds the nearest pixels; accept it if its area (scaled from
320×240 to the image size) is within ``[min_area, max_area]``.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class BlobConfig:
    """Blob extraction parameters (DESIGN §5). Areas are in pixels at 320×240 and scale with the image.

    Attributes:
        near, far: depth window in metres.
        depth_margin: metres behind the nearest point that still belong to the blob.
        min_area, max_area: accepted blob area in pixels at 320×240.
        open_px: side of the square opening kernel in pixels at 320×240 (0 disables it).
        near_percentile: percentile of in-window depths taken as the nearest depth.
    """

    near: float = 0.25
    far: float = 1.25
    depth_margin: float = 0.12
    min_area: int = 300
    max_area: int = 5000
    open_px: int = 3
    near_percentile: float = 0.5

    def __post_init__(self) -> None:
        if not 0 <= self.near < self.far:
            raise ValueError(f"depth window must satisfy 0 <= near < far, got {self.near}..{self.far}")
        if not 0 < self.min_area <= self.max_area:
            raise ValueError(f"blob area must satisfy 0 < min_area <= max_area, got {self.min_area}..{self.max_area}")
        if self.depth_margin <= 0:
            raise ValueError("depth_margin must be positive")


@dataclass(frozen=True)
class Blob:
    """box: (x1, y1, x2, y2) 0-based pixels (x2, y2 exclusive); area in pixels; depth in metres."""

    box: tuple[float, float, float, float]
    area: int
    depth: float


def closest_blob(depth: np.ndarray, cfg: BlobConfig = BlobConfig()) -> Blob | None:
    """The closest blob of a float32 [H, W] depth image in metres (0, NaN or inf = no reading)."""
    if depth.ndim != 2:
        raise ValueError(f"depth must be a [H, W] array in metres, got shape {depth.shape}")
    h, w = depth.shape
    scale = (h * w) / (320 * 240)
    d = np.nan_to_num(depth.astype(np.float32, copy=False), nan=0.0, posinf=0.0)
    window = (d >= cfg.near) & (d <= cfg.far)
    if not window.any():
        return None
    d0 = float(np.percentile(d[window], cfg.near_percentile))
    mask = (window & (d <= d0 + cfg.depth_margin)).astype(np.uint8)
    k = max(1, int(round(cfg.open_px * np.sqrt(scale))))
    if cfg.open_px > 0 and k > 1:
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((k, k), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return None
    # The component holding the most of the nearest pixels (within 2 cm of d0) is the held object.
    near_lab = labels[(d <= d0 + 0.02) & (mask > 0)]
    near_lab = near_lab[near_lab > 0]
    if near_lab.size == 0:
        return None
    best = int(np.bincount(near_lab).argmax())
    x, y, bw, bh, area = (int(v) for v in stats[best])
    if not cfg.min_area * scale <= area <= cfg.max_area * scale:
        return None
    blob_depth = float(np.median(d[labels == best]))
    return Blob((float(x), float(y), float(x + bw), float(y + bh)), area, blob_depth)
