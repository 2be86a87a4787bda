"""The selector's policy on fixed scores (each threshold boundary, no box, a low box, the skip band), and
the Selector on message streams: pairing by seq, out-of-order input, garbage refused and counted."""
from __future__ import annotations

import numpy as np
import pytest

from r1det.bus import Annotation, AnnotationRequest, Detections, Image
from r1det.refinement.selection import HIST_EDGES, Histogram, Selector, SelectorConfig, decide, image_score

CFG = SelectorConfig(th_low=0.3, th_high=0.4, th_min=0.1)  # the paper's values, easy to read here


# ------------------------------------------------------------------ policy
def test_no_box_is_asked():
    d = decide([], CFG)
    assert (d.action, d.cause, d.score) == ("ask", "no_box", None)
    assert d.reason.startswith("no_box: ")


def test_one_low_box_is_asked_whatever_the_mean():
    d = decide([0.9, 0.95, 0.05], CFG, ["a", "b", "c"])  # mean 0.63 > th_high, but one box < th_min
    assert (d.action, d.cause) == ("ask", "low_box") and "c" in d.detail
    assert d.score == pytest.approx(np.mean([0.9, 0.95, 0.05]))


def test_th_min_boundary_is_not_low():
    assert decide([0.1, 0.9], CFG).action == "self"           # a box at exactly th_min is fine: mean 0.5
    assert decide([0.0999, 0.9], CFG).cause == "low_box"


def test_low_score_below_th_low():
    d = decide([0.2, 0.25], CFG)
    assert (d.action, d.cause) == ("ask", "low_score") and d.score == pytest.approx(0.225)


def test_th_low_boundary_is_skipped_not_asked():
    assert decide([0.3], CFG).action == "skip"
    assert decide([0.2999], CFG).cause == "low_score"


def test_skip_band_between_thresholds():
    for s in ([0.35], [0.3, 0.5], [0.4]):
        d = decide(s, CFG)
        assert (d.action, d.cause, d.reason) == ("skip", "", "")


def test_self_label_above_th_high_only():
    assert decide([0.4], CFG).action == "skip"                # th_high itself is not above it
    d = decide([0.4001], CFG)
    assert d.action == "self" and d.cause == ""
    assert decide([1.7, 0.9], CFG).action == "self"           # FALKON scores can exceed 1


def test_low_box_checked_before_low_score():
    assert decide([0.05, 0.1], CFG).cause == "low_box"


def test_image_score_is_the_mean():
    assert image_score([]) is None
    assert image_score([0.2, 0.4, 0.9]) == pytest.approx(0.5)


@pytest.mark.parametrize("kw", [dict(th_low=0.5, th_high=0.4), dict(th_min=0.35), dict(th_low=float("nan")),
                                dict(th_high=float("inf"))])
def test_bad_thresholds_are_refused(kw):
    with pytest.raises(ValueError):
        SelectorConfig(**{"th_low": 0.3, "th_high": 0.4, "th_min": 0.1, **kw})


def test_histogram_fixed_bins():
    h = Histogram()
    for v in (-0.1, 0.0, 0.049, 0.05, 1.99, 2.0, 5.0):
        h.add(v)
    d = h.to_dict()
    assert d["edges"] == list(HIST_EDGES) and len(d["counts"]) == len(HIST_EDGES) - 1
    assert (d["below"], d["above"], d["counts"][0], d["counts"][1], d["counts"][-1]) == (1, 2, 2, 1, 1)


# ------------------------------------------------------------------ the Selector on messages
W, H = 64, 48


def frame(seq: int, w: int = W, h: int = H) -> Image:
    return Image.rgb(np.full((h, w, 3), seq % 255, np.uint8), seq=seq)


def preds(seq: int, scores, labels=None, boxes=None, w: int = W, h: int = H) -> Detections:
    n = len(scores)
    boxes = np.tile([[4, 4, 20, 20]], (n, 1)) if boxes is None else boxes
    return Detections(seq=seq, image_seq=seq, boxes=np.asarray(boxes, np.float32).reshape(-1, 4),
                      scores=np.asarray(scores, np.float32), labels=labels or ["mug"] * n, classes=["mug"],
                      width=w, height=h)


@pytest.fixture
def sel():
    s = Selector(CFG, capacity=4)
    s.start()
    return s


def test_self_label_message(sel):
    assert sel.put_image(frame(7)) is None
    out = sel.put_predictions(preds(7, [0.8, 0.6], ["mug", "cup"]))
    assert out is not None and out.decision.action == "self" and out.request is None
    a = out.annotation
    assert isinstance(a, Annotation)
    assert (a.seq, a.request_id, a.image_seq, a.annotator, a.image, a.labels) == (7, "self-7", 7, "self", None,
                                                                                    ["mug", "cup"])
    assert np.array_equal(a.boxes, [[4, 4, 20, 20]] * 2)
    assert sel.stats()["self_labelled"] == 1 and sel.stats()["seen"] == 1


def test_ask_message_carries_frame_and_predictions(sel):
    sel.put_predictions(preds(3, [0.2], ["mug"]))       # predictions first: order does not matter
    out = sel.put_image(frame(3))
    assert out is not None and out.annotation is None
    r = out.request
    assert isinstance(r, AnnotationRequest)
    assert (r.seq, r.request_id, r.image.seq, r.labels) == (3, "ws-3", 3, ["mug"])
    assert r.reason.startswith("low_score: ") and np.allclose(r.scores, [0.2])
    assert np.array_equal(r.image.data, frame(3).data)
    sel.put_image(frame(4))
    assert sel.put_predictions(preds(4, [])).request.reason.startswith("no_box")
    st = sel.stats()
    assert st["asked"] == {"no_box": 1, "low_box": 0, "low_score": 1, "total": 2}


def test_skip_and_counts(sel):
    sel.put_image(frame(1))
    out = sel.put_predictions(preds(1, [0.37]))
    assert out.decision.action == "skip" and out.annotation is None and out.request is None
    st = sel.stats()
    assert st["skipped"] == 1 and st["image_scores"]["counts"][7] == 1  # 0.37 in [0.35, 0.40)


def test_out_of_order_and_losses_are_counted(sel):
    sel.put_image(frame(10))
    sel.put_image(frame(11))
    assert sel.put_predictions(preds(11, [0.8])) is not None   # 11 pairs; frame 10 can never pair
    assert sel.put_predictions(preds(10, [0.8])) is None       # too old
    pairing = sel.stats()["pairing"]["streams"]
    assert pairing["image"]["skipped"] == 1 and pairing["predictions"]["too_old"] == 1
    assert sel.stats()["seen"] == 1


def test_nothing_decided_while_stopped():
    s = Selector(CFG)
    assert s.put_image(frame(1)) is None and s.put_predictions(preds(1, [0.9])) is None
    s.start()
    s.put_image(frame(2))
    assert s.put_predictions(preds(2, [0.9])) is not None
    s.stop()
    assert s.put_image(frame(3)) is None
    st = s.stats()
    assert st["idle"] == {"image": 1, "predictions": 0} and st["seen"] == 1 and not st["active"]
    s.start()  # a new session counts from zero
    assert s.stats()["seen"] == 0 and s.stats()["sessions"] == 2


@pytest.mark.parametrize("bad, reason", [
    (lambda: (frame(5), preds(5, [0.9], boxes=[[10, 10, 70, 20]])), "box_outside"),
    (lambda: (frame(5), preds(5, [0.9], boxes=[[-3, 10, 20, 20]])), "box_outside"),
    (lambda: (frame(5), preds(5, [0.9], labels=["soda can"])), "bad_label"),
    (lambda: (frame(5), preds(5, [0.9], labels=["_mug"])), "bad_label"),
    (lambda: (frame(5), preds(5, [0.9], w=320, h=240)), "size_mismatch"),
    (lambda: (Image.depth(np.ones((H, W), np.float32), seq=5), preds(5, [0.9])), "bad_image"),
])
def test_garbage_is_refused_and_counted(sel, bad, reason):
    img, det = bad()
    sel.put_image(img)
    assert sel.put_predictions(det) is None
    st = sel.stats()
    assert st["refused"][reason] == 1 and st["refused"]["total"] == 1 and st["seen"] == 0
    sel.put_image(frame(6))                                   # the next good frame is decided
    assert sel.put_predictions(preds(6, [0.9])).decision.action == "self"


def test_box_on_the_border_is_inside(sel):
    sel.put_image(frame(8))
    assert sel.put_predictions(preds(8, [0.9], boxes=[[0, 0, W, H]])).decision.action == "self"


def test_thresholds_change_at_run_time(sel):
    sel.set_config(SelectorConfig(th_low=0.1, th_high=0.2, th_min=0.05))
    sel.put_image(frame(1))
    assert sel.put_predictions(preds(1, [0.25])).decision.action == "self"
    assert sel.stats()["thresholds"] == {"th_low": 0.1, "th_high": 0.2, "th_min": 0.05}
