"""Answers from boxes: the most confident box near the centre; left / centre / right."""
from __future__ import annotations

import numpy as np
import pytest

from r1det.manager.scene import centre_detection, locate

W, H = 320, 240


def test_centre_detection_prefers_confident_central_boxes():
    boxes = np.array([[0, 0, 100, 100],       # far from the centre
                      [100, 60, 220, 180],    # contains the centre
                      [170, 125, 200, 150],   # centre 185,137: within 0.2*320 = 64 px
                      [0, 0, 319, 239]], np.float32)
    assert centre_detection(boxes, [0.9, 0.5, 0.6, 0.1], list("abcd"), W, H) == 2
    assert centre_detection(boxes[:1], [0.9], ["a"], W, H) is None
    assert centre_detection(boxes[2:3], [0.9], ["c"], W, H, radius=0.05) is None
    assert centre_detection(boxes[3:], [0.1], ["d"], W, H) == 0  # a huge box still contains the centre


def test_empty_inputs():
    assert centre_detection(np.zeros((0, 4)), [], [], W, H) is None
    assert locate(np.zeros((0, 4)), [], [], "mug", W) is None


def test_locate_thirds_and_most_confident():
    boxes = np.array([[0, 0, 40, 40], [280, 0, 319, 40], [140, 0, 180, 40]], np.float32)
    assert locate(boxes, [0.5, 0.6, 0.7], ["mug", "cup", "book"], "mug", W) == "left"
    assert locate(boxes, [0.5, 0.6, 0.7], ["mug", "cup", "book"], "cup", W) == "right"
    assert locate(boxes, [0.5, 0.6, 0.7], ["mug", "cup", "book"], "book", W) == "centre"
    assert locate(boxes, [0.5, 0.9, 0.7], ["mug", "mug", "book"], "mug", W) == "right"
    assert locate(boxes, [0.5, 0.6, 0.7], ["mug", "cup", "book"], "toy", W) is None


def test_bad_inputs():
    with pytest.raises(ValueError, match="as many"):
        centre_detection(np.zeros((2, 4)), [0.1], ["a", "b"], W, H)
    with pytest.raises(ValueError, match="positive"):
        centre_detection(np.zeros((0, 4)), [], [], 0, H)
    with pytest.raises(ValueError, match="width"):
        locate(np.zeros((0, 4)), [], [], "a", 0)
