"""Pictures of simulator frames for people: boxes with labels, colour-mapped depth, mosaics."""
from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from .frame import CameraFrame, Frame, GtBox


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
    out = np.ascontiguousarray(rgb).copy()
    scale = max(0.3, out.shape[0] / 600)
    for b in boxes:
        x1, y1, x2, y2 = (int(round(v)) for v in b.box)
        cv2.rectangle(out, (x1, y1), (x2 - 1, y2 - 1), color, 1)
        (tw, th), _ = cv2.getTextSize(b.label, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
        ty = y1 - 2 if y1 - th - 4 >= 0 else min(y2 + th + 2, out.shape[0] - 2)
        cv2.rectangle(out, (x1, ty - th - 2), (x1 + tw + 2, ty + 2), color, -1)
        cv2.putText(out, b.label, (x1 + 1, ty), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 1, cv2.LINE_AA)
    return out


def _caption(img: np.ndarray, text: str) -> np.ndarray:
    bar = np.full((22, img.shape[1], 3), 30, np.uint8)
    cv2.putText(bar, text, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (240, 240, 240), 1, cv2.LINE_AA)
    return np.concatenate([bar, img], 0)


def snapshot_mosaic(frame: Frame, title: str = "") -> np.ndarray:
    """One picture of a frame: per camera a row with RGB + boxes and colour-mapped depth + boxes.

    Returns:
        uint8 [H', W', 3] RGB mosaic.
    """
    rows = []
    for name, cam in frame.cameras.items():
        cam: CameraFrame
        rgb = _caption(draw_boxes(cam.rgb, cam.gt), f"{name} RGB + ground truth ({len(cam.gt)} boxes)")
        dep = _caption(draw_boxes(colorize_depth(cam.depth), cam.gt), f"{name} depth 0.3-2.5 m")
        rows.append(np.concatenate([rgb, dep], 1))
    mosaic = np.concatenate(rows, 0)
    return _caption(mosaic, title) if title else mosaic
