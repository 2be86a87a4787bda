"""Pictures of simulator frames for people: boxes with labels, colour-mapped depth, mosaics."""
from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from r1det.drawing import caption_bar as _caption
from r1det.drawing import draw_labelled_boxes

from .frame import GtBox, SimFrame


def colorize_depth(depth: np.ndarray, near_m: float = 0.3, far_m: float = 2.5) -> np.ndarray:
    """Depth float [H, W] metres -> uint8 [H, W, 3] RGB (turbo colour map, near = red; 0 -> black)."""
    if depth.ndim != 2:
        raise ValueError(f"depth must be [H, W], got shape {depth.shape}")
    t = np.clip((depth - near_m) / (far_m - near_m), 0, 1)
    img = cv2.applyColorMap(((1 - t) * 255).astype(np.uint8), cv2.COLORMAP_TURBO)[:, :, ::-1].copy()
    img[depth <= 0] = 0
    return img


def draw_boxes(rgb: np.ndarray, boxes: Sequence[GtBox], color: tuple[int, int, int] = (255, 230, 0)) -> np.ndarray:
    """Copy of ``rgb`` uint8 [H, W, 3] with each box outlined and labelled (no boxes: plain copy)."""
    return draw_labelled_boxes(rgb, [b.box for b in boxes], [b.label for b in boxes], color)


def snapshot_mosaic(frame: SimFrame, title: str = "") -> np.ndarray:
    """One picture of a frame: per camera a row with RGB + boxes and colour-mapped depth + boxes.

    Returns:
        uint8 [H', W', 3] RGB mosaic.
    """
    rows = []
    for name, cam in frame.cameras.items():
        rgb = _caption(draw_boxes(cam.rgb, cam.gt), f"{name} RGB + ground truth ({len(cam.gt)} boxes)")
        dep = _caption(draw_boxes(colorize_depth(cam.depth), cam.gt), f"{name} depth 0.3-2.5 m")
        rows.append(np.concatenate([rgb, dep], 1))
    mosaic = np.concatenate(rows, 0)
    return _caption(mosaic, title) if title else mosaic
