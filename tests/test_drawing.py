"""Captioned boxes: the caption sits on the box's top edge, above it or, at the image's top, inside it."""
from __future__ import annotations

import numpy as np

from r1det.drawing import draw_labelled_boxes

YELLOW = (255, 230, 0)


def caption_rows(img: np.ndarray, x: int, box_bottom: int) -> np.ndarray:
    """Rows where column ``x`` (inside the caption, left of the box's right side) is the caption's colour,
    but for the box's own bottom outline (row ``box_bottom - 1``)."""
    rows = np.flatnonzero((img[:, x] == YELLOW).all(axis=1))
    return rows[rows != box_bottom - 1]


def test_the_caption_is_above_the_box_or_inside_its_top_never_below():
    black = np.zeros((240, 320, 3), np.uint8)
    low = draw_labelled_boxes(black, [[40, 100, 200, 200]], ["book_4"], YELLOW)
    rows = caption_rows(low, 45, 200)
    assert rows.max() <= 101 and rows.min() >= 80  # above the box, touching its top edge

    top = draw_labelled_boxes(black, [[40, 0, 200, 120]], ["flower_5"], YELLOW)
    rows = caption_rows(top, 45, 120)
    assert rows.min() >= 0 and rows.max() <= 25  # inside the box's top, not at its bottom (y 120)
