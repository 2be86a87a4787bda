import numpy as np
import pytest

from r1det.sim import CameraFrame, GtBox, SimFrame
from r1det.sim.draw import colorize_depth, draw_boxes, snapshot_mosaic


def test_draw_no_boxes_is_a_plain_copy():
    rgb = np.random.default_rng(0).integers(0, 255, (40, 60, 3), dtype=np.uint8)
    out = draw_boxes(rgb, [])
    assert np.array_equal(out, rgb) and out is not rgb


def test_draw_box_outlines_its_border_only():
    rgb = np.zeros((60, 80, 3), np.uint8)
    out = draw_boxes(rgb, [GtBox("mug_1", (20.0, 30.0, 50.0, 55.0), 100)], color=(255, 0, 0))
    assert (out[54, 20:50] == (255, 0, 0)).all()  # bottom edge at y2 - 1
    assert (out[30:55, 49] == (255, 0, 0)).all()  # right edge at x2 - 1
    assert not out[40:50, 25:45].any()  # inside untouched
    assert out[:30].any()  # the label is drawn above the box


def test_colorize_depth():
    d = np.array([[0.0, 0.3], [1.4, 10.0]], np.float32)
    img = colorize_depth(d)
    assert img.shape == (2, 2, 3) and img.dtype == np.uint8
    assert not img[0, 0].any()  # no hit -> black
    assert not np.array_equal(img[0, 1], img[1, 1])  # near and far differ
    with pytest.raises(ValueError, match=r"\[H, W\]"):
        colorize_depth(np.zeros((2, 2, 1)))


def test_mosaic_layout():
    cam = CameraFrame(rgb=np.zeros((24, 32, 3), np.uint8), depth=np.ones((24, 32), np.float32), gt=[])
    frame = SimFrame(seq=0, stamp=0.0, cameras={"head": cam, "torso": cam}, joints={})
    assert snapshot_mosaic(frame).shape == (2 * (24 + 22), 64, 3)
    assert snapshot_mosaic(frame, "title").shape == (22 + 2 * (24 + 22), 64, 3)
