"""Box operations (r1det.boxes): hand-computed cases, edge cases, and IoU against torchvision's."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from r1det.boxes import area, as_boxes, centre, centres, clip, iou, pair_iou

A = (0.0, 0.0, 10.0, 10.0)


def test_iou_by_hand():
    assert pair_iou(A, A) == 1.0
    assert pair_iou(A, (0.0, 0.0, 10.0, 5.0)) == 0.5                      # half inside
    assert pair_iou(A, (5.0, 0.0, 15.0, 10.0)) == pytest.approx(50 / 150)  # half overlap
    assert pair_iou(A, (10.0, 0.0, 20.0, 10.0)) == 0.0                     # touching edges share no pixel
    assert pair_iou(None, A) == 0.0 and pair_iou(A, None) == 0.0           # e.g. no blob
    assert pair_iou((3, 3, 3, 3), (3, 3, 3, 3)) == 0.0                     # empty union


def test_iou_matrix_shapes():
    m = iou([A, (20, 20, 30, 30)], [A, (0, 0, 10, 5), (5, 5, 6, 6)])
    assert m.shape == (2, 3)
    assert m[0] == pytest.approx([1.0, 0.5, 0.01]) and (m[1] == 0).all()
    assert iou(np.zeros((0, 4)), [A]).shape == (0, 1) and iou([A], []).shape == (1, 0)


def test_area_centre_and_clip():
    assert area([A, (2, 3, 5, 9), (5, 5, 4, 4)]).tolist() == [100.0, 18.0, 0.0]
    assert centre((10, 20, 30, 60)) == (20.0, 40.0)
    assert centres([(10, 20, 30, 60), A]).tolist() == [[20.0, 40.0], [5.0, 5.0]]
    assert centres([]).shape == (0, 2)
    assert clip([(-5, -1, 330, 100), (400, 10, 420, 20)], 320, 240).tolist() == [[0, 0, 320, 100],
                                                                                   [320, 10, 320, 20]]
    assert area(clip([(400, 10, 420, 20)], 320, 240)).tolist() == [0.0]  # outside: empty
    with pytest.raises(ValueError, match="image size"):
        clip([A], 0, 240)


def test_as_boxes_shapes():
    assert as_boxes([]).shape == (0, 4)
    assert as_boxes(A).shape == (1, 4) and as_boxes(np.float32([A])).dtype == np.float64
    with pytest.raises(ValueError, match=r"\[N, 4\]"):
        as_boxes(np.zeros((2, 3)))


boxes = st.tuples(st.integers(0, 60), st.integers(0, 60), st.integers(1, 40), st.integers(1, 40)).map(
    lambda t: (float(t[0]), float(t[1]), float(t[0] + t[2]), float(t[1] + t[3])))


@settings(max_examples=60, deadline=None)
@given(st.lists(boxes, min_size=1, max_size=5), st.lists(boxes, min_size=1, max_size=5))
def test_iou_equals_torchvision(a, b):
    import torch
    from torchvision.ops import box_iou

    expected = box_iou(torch.tensor(a, dtype=torch.float64), torch.tensor(b, dtype=torch.float64)).numpy()
    got = iou(a, b)
    assert got == pytest.approx(expected, abs=1e-12)
    assert got == pytest.approx(iou(b, a).T) and ((got >= 0) & (got <= 1)).all()
