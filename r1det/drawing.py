"""Boxes with labels drawn on images, for people (snapshots, the detector's ``/detection/img:o``)."""
from __future__ import annotations

from collections.abc import Sequence
from typing import cast

import cv2
import numpy as np

Color = tuple[int, int, int]


def draw_labelled_boxes(rgb: np.ndarray, boxes: np.ndarray | Sequence[Sequence[float]], texts: Sequence[str],
                        colors: Color | Sequence[Color] = (255, 230, 0)) -> np.ndarray:
    """Copy of ``rgb`` uint8 [H, W, 3] with each box (xyxy pixels, [N, 4]) outlined and captioned.

    ``colors`` is one RGB colour for all boxes or one per box.
    """
    out = np.ascontiguousarray(rgb).copy()
    scale = max(0.3, out.shape[0] / 600)
    per_box = len(colors) > 0 and not isinstance(colors[0], (int, np.integer))
    for i, (box, text) in enumerate(zip(boxes, texts)):
        color = tuple(int(c) for c in cast(Color, colors[i] if per_box else colors))
        x1, y1, x2, y2 = (int(round(float(v))) for v in box)
        cv2.rectangle(out, (x1, y1), (x2 - 1, y2 - 1), color, 1)
        (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
        # above the box; a box at the image's top edge gets it inside its top (below the box it would
        # read as the caption of whatever lies under it)
        ty = y1 - 2 if y1 - th - 4 >= 0 else min(y1 + th + 3, out.shape[0] - 2)
        cv2.rectangle(out, (x1, ty - th - 2), (x1 + tw + 2, ty + 2), color, -1)
        cv2.putText(out, text, (x1 + 1, ty), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 1, cv2.LINE_AA)
    return out


def draw_scored_boxes(rgb: np.ndarray, boxes: np.ndarray | Sequence[Sequence[float]],
                      scores: np.ndarray | Sequence[float],
                      labels: Sequence[str]) -> np.ndarray:
    """Copy of ``rgb`` uint8 [H, W, 3] with detections (xyxy pixels [N, 4], scores [N], labels [N]) drawn, each
    captioned "label score" in its class colour (:func:`class_color`)."""
    texts = [f"{lab} {float(s):.2f}" for lab, s in zip(labels, scores)]
    return draw_labelled_boxes(rgb, boxes, texts, [class_color(lab) for lab in labels])


def caption_bar(img: np.ndarray, text: str) -> np.ndarray:
    """``img`` with a 22-pixel dark bar holding ``text`` on top ([H + 22, W, 3])."""
    bar = np.full((22, img.shape[1], 3), 30, np.uint8)
    cv2.putText(bar, text, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (240, 240, 240), 1, cv2.LINE_AA)
    return np.concatenate([bar, img], 0)


def class_color(name: str) -> Color:
    """A stable, saturated RGB colour for a class name."""
    hue = (sum(ord(c) * 31 ** i for i, c in enumerate(name)) % 180)
    hsv = np.array([[[hue, 200, 255]]], np.uint8)
    r, g, b = (int(v) for v in cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0])
    return r, g, b
