"""The closest depth blob → a bounding box: automatic ground truth for a hand-held object.

As in the original pipeline (dispBlobber / the "automatic ground-truth extractor"), the person holds
the object out towards the robot, so the object is the closest thing to the camera. From the depth
image alone (metres; 0, NaN or inf = no reading):

1. keep pixels inside the depth window ``[near, far]``;
2. take the nearest depth ``d0`` as a low percentile of the in-window depths (robust to single-pixel
   noise);
3. keep pixels closer than ``d0 + depth_margin`` (the *largest* depth extent an object may have),
   optionally clean them with a morphological opening, and take the connected component that holds
   most of the pixels within ``seed_margin`` of ``d0``;
4. **cut that component in depth where the object ends** (:func:`plateau_cut`): the object is bounded
   by depth discontinuities — it stands in front of the hand that holds it, of the teacher and of the
   room — so, sweeping a depth threshold back from ``d0``, the component's area first grows over the
   object and then stops growing (a *plateau*) before the hand and the forearm behind it start to be
   added. The blob is the component's pixels in front of the end of the first plateau found at
   least ``min_margin`` behind ``d0``; without a plateau the whole ``depth_margin`` is kept;
5. accept the blob if its area (scaled from 320×240 to the image size) is within
   ``[min_area, max_area]``.

Why the cut (measured with ``r1det bench blobber``, docs/blobber.md): with a fixed 0.12 m margin the
teacher's forearm, which recedes continuously from the hand, was part of the blob in most frames and
stretched the box (IoU < 0.7 for small or flat objects: toy, badges, wallets, phones), while a tight
fixed margin (≤ 0.05 m) cuts objects that are deep along the view (a tilted book or bottle, a sprayer
pointing at the robot). The plateau adapts the margin per frame, from depth only.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

#: The reference resolution of the pixel parameters (areas and kernel sizes scale from it).
REF_PIXELS = 320 * 240


@dataclass(frozen=True)
class BlobConfig:
    """Blob extraction parameters (DESIGN §5). Areas are in pixels at 320×240 and scale with the image.

    Attributes:
        near, far: depth window in metres.
        depth_margin: the largest depth extent of a blob, metres behind the nearest depth ``d0``.
        min_area, max_area: accepted blob area in pixels at 320×240. ``max_area`` is 30000 (39 % of the
            image) rather than DESIGN's 5000: a book held at 0.3–0.4 m covers up to ≈ 19000 px at
            320×240 (58° field of view), and 5000 rejected every large or near object.
        open_px: side of the square opening kernel in pixels at 320×240 (0 disables it, the default:
            the simulated depth has no speckle, and a 3 px opening erased flower stems and the thin
            edge of badges and phones seen side-on; use 3 on a noisy sensor).
        near_percentile: percentile of in-window depths taken as the nearest depth ``d0``.
        seed_margin: metres behind ``d0`` of the pixels that pick the connected component.
        min_margin: the depth cut is at least this many metres behind ``d0``.
        depth_step: resolution of the depth sweep in metres.
        plateau_window: metres over which the area must (almost) stop growing to count as a plateau.
        plateau_growth: the area may grow by at most this fraction over ``plateau_window`` on a plateau.
    """

    near: float = 0.25
    far: float = 1.25
    depth_margin: float = 0.2
    min_area: int = 300
    max_area: int = 30000
    open_px: int = 0
    near_percentile: float = 0.5
    seed_margin: float = 0.02
    min_margin: float = 0.02
    depth_step: float = 0.0025
    plateau_window: float = 0.005
    plateau_growth: float = 0.02

    def __post_init__(self) -> None:
        if not 0 <= self.near < self.far:
            raise ValueError(f"depth window must satisfy 0 <= near < far, got {self.near}..{self.far}")
        if not 0 < self.min_area <= self.max_area:
            raise ValueError(f"blob area must satisfy 0 < min_area <= max_area, got {self.min_area}..{self.max_area}")
        if self.depth_margin <= 0:
            raise ValueError("depth_margin must be positive")
        if self.open_px < 0:
            raise ValueError(f"open_px must be >= 0, got {self.open_px}")
        if not 0 <= self.near_percentile <= 100:
            raise ValueError(f"near_percentile must be within 0..100, got {self.near_percentile}")
        if self.seed_margin <= 0:
            raise ValueError("seed_margin must be positive")
        if not 0 <= self.min_margin <= self.depth_margin:
            raise ValueError(f"min_margin must be within 0..depth_margin, got {self.min_margin}")
        if not 0 < self.depth_step <= self.depth_margin:
            raise ValueError(f"depth_step must be within (0, depth_margin], got {self.depth_step}")
        if self.plateau_window <= 0:
            raise ValueError("plateau_window must be positive")
        if self.plateau_growth < 0:
            raise ValueError("plateau_growth must be >= 0")


@dataclass(frozen=True)
class Blob:
    """The closest blob.

    Attributes:
        box: (x1, y1, x2, y2) 0-based pixels (x2, y2 exclusive, as the simulator's ground truth).
        area: pixels in the blob.
        depth: median depth of the blob in metres.
        margin: where the blob was cut, metres behind the nearest depth (see :func:`plateau_cut`).
    """

    box: tuple[float, float, float, float]
    area: int
    depth: float
    margin: float = 0.0


def plateau_cut(rel_depth: np.ndarray, cfg: BlobConfig = BlobConfig()) -> float:
    """Where to cut a blob in depth: metres behind its nearest depth.

    Args:
        rel_depth: float [N] depths of the candidate component's pixels minus ``d0`` (metres, >= 0).
        cfg: ``depth_step``, ``plateau_window``, ``plateau_growth``, ``min_margin``, ``depth_margin``.

    Returns:
        The end of the first plateau, ``t + plateau_window``, where ``t >= min_margin`` is the smallest
        multiple of ``depth_step`` such that the pixels closer than ``t`` grow by at most
        ``plateau_growth`` of their number when ``t`` grows by ``plateau_window`` (the few pixels on the
        plateau are kept: they are the object's far rim more often than the hand);
        ``depth_margin`` if there is no such plateau.
    """
    n_bins = max(1, int(round(cfg.depth_margin / cfg.depth_step)))
    step = cfg.depth_margin / n_bins
    area = np.cumsum(np.histogram(rel_depth, bins=n_bins, range=(0.0, cfg.depth_margin))[0])  # area[k]: < (k+1) step
    w = max(1, int(round(cfg.plateau_window / step)))
    k0 = max(0, int(np.ceil(cfg.min_margin / step - 1e-9)) - 1)
    if k0 + w >= n_bins:
        return cfg.depth_margin
    ks = np.arange(k0, n_bins - w)
    flat = (area[ks + w] - area[ks]) <= cfg.plateau_growth * area[ks]
    flat &= area[ks] > 0
    hit = np.flatnonzero(flat)
    return float((ks[hit[0]] + 1 + w) * step) if hit.size else cfg.depth_margin


def closest_blob(depth: np.ndarray, cfg: BlobConfig = BlobConfig()) -> Blob | None:
    """The closest blob of a depth image.

    Args:
        depth: float [H, W] depth in metres along the optical axis (0, NaN or inf = no reading).
        cfg: parameters (pixel values at 320×240, scaled by ``H·W / 320·240``).

    Returns:
        The blob, or None when nothing is in the depth window or the blob's area is out of range.

    Raises:
        ValueError: ``depth`` is not a non-empty 2-D array.
    """
    depth = np.asarray(depth)
    if depth.ndim != 2 or depth.size == 0:
        raise ValueError(f"depth must be a [H, W] array in metres, got shape {depth.shape}")
    h, w = depth.shape
    scale = (h * w) / REF_PIXELS
    d = np.nan_to_num(depth.astype(np.float32, copy=False), nan=0.0, posinf=0.0, neginf=0.0)
    window = (d >= cfg.near) & (d <= cfg.far)
    if not window.any():
        return None
    d0 = float(np.percentile(d[window], cfg.near_percentile))
    mask: np.ndarray = (window & (d <= d0 + cfg.depth_margin)).astype(np.uint8)
    k = int(round(cfg.open_px * np.sqrt(scale)))
    if k > 1:
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((k, k), np.uint8))
    n, labels, _, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return None
    # The component holding the most of the nearest pixels is the held object (with hand and arm).
    near_lab = labels[(d <= d0 + cfg.seed_margin) & (mask > 0)]
    near_lab = near_lab[near_lab > 0]
    if near_lab.size == 0:
        return None
    comp = labels == int(np.bincount(near_lab).argmax())
    margin = plateau_cut(d[comp] - d0, cfg)
    blob = comp & (d < d0 + margin)
    area = int(blob.sum())
    if not cfg.min_area * scale <= area <= cfg.max_area * scale:
        return None
    ys, xs = np.nonzero(blob)
    box = (float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1))
    return Blob(box, area, float(np.median(d[blob])), margin)
