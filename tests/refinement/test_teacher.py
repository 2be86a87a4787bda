"""The simulated teacher on fixed ground truth: pairing by frame seq, min_visible_px, the allow-list,
noise off by default and seeded, the delay, and requests dropped (no truth, bad, duplicate)."""
from __future__ import annotations

import numpy as np
import pytest

from r1det.bus import AnnotationRequest, GroundTruth, Image
from r1det.refinement.teacher import Teacher, TeacherConfig
from tests.helpers import Clock

W, H = 64, 48


def gt(seq: int, camera: str = "head", labels=("mug", "cup", "book"), vis=(500, 50, 300)) -> GroundTruth:
    boxes = np.array([[2, 2, 20, 20], [30, 5, 40, 15], [10 + seq % 5, 25, 50, 45]], np.float32)[: len(labels)]
    return GroundTruth(seq=seq, image_seq=seq, camera=camera, boxes=boxes, labels=list(labels),
                       visible_px=np.asarray(vis, np.int32))


def req(seq: int, rid: str | None = None) -> AnnotationRequest:
    return AnnotationRequest(seq=seq, request_id=f"ws-{seq}" if rid is None else rid,
                             image=Image.rgb(np.zeros((H, W, 3), np.uint8), seq=seq), reason="no_tracks: -")


def test_answers_from_the_truth_of_that_very_frame():
    t = Teacher(TeacherConfig(min_visible_px=100))
    for s in (4, 5, 6):
        t.add_truth(gt(s))
    t.add_truth(gt(5, camera="torso"))                   # the chest camera's truth is not kept
    t.ask(req(5))
    (a,) = t.poll()
    assert (a.request_id, a.image_seq, a.annotator, a.image) == ("ws-5", 5, "teacher", None)
    assert a.labels == ["mug", "book"]                   # the cup has 50 visible px < 100
    assert np.array_equal(a.boxes, gt(5).boxes[[0, 2]])
    st = t.stats()
    assert (st["requests"], st["images_annotated"], st["boxes_drawn"]) == (1, 1, 2)
    assert st["truth"]["other_camera"] == 1 and st["truth"]["hidden"] == 1 and st["pending"] == 0


def test_min_visible_px_zero_draws_everything_and_allow_list_filters():
    t = Teacher(TeacherConfig(min_visible_px=0, labels=("cup", "book")))
    t.add_truth(gt(1))
    t.ask(req(1))
    assert t.poll()[0].labels == ["cup", "book"] and t.stats()["truth"]["unknown_label"] == 1


def test_bad_ground_truth_label_is_not_drawn():
    t = Teacher()
    t.add_truth(gt(1, labels=("mug", "soda can"), vis=(500, 500)))
    t.ask(req(1))
    assert t.poll()[0].labels == ["mug"] and t.stats()["truth"]["bad_label"] == 1


def test_noise_is_off_by_default():
    cfg = TeacherConfig()
    assert (cfg.noise, cfg.miss_prob, cfg.wrong_label_prob, cfg.delay) == (0, 0, 0, 0)
    t = Teacher(cfg)
    t.add_truth(gt(2))
    t.ask(req(2))
    assert np.array_equal(t.poll()[0].boxes, gt(2).boxes[[0, 2]])
    assert t.stats()["noise"] == {"jittered": 0, "missed": 0, "wrong_label": 0, "delayed": 0}


def answers(cfg: TeacherConfig, n: int = 20):
    t = Teacher(cfg)
    out = []
    for s in range(n):
        t.add_truth(gt(s))
        t.ask(req(s))
        out += t.poll()
    return t, out


def test_noise_is_seeded_and_inside_the_image():
    cfg = TeacherConfig(noise=3.0, miss_prob=0.3, wrong_label_prob=0.3, seed=7)
    t1, a1 = answers(cfg)
    _, a2 = answers(cfg)
    _, a3 = answers(TeacherConfig(noise=3.0, miss_prob=0.3, wrong_label_prob=0.3, seed=8))
    assert [a.labels for a in a1] == [a.labels for a in a2]
    assert all(np.array_equal(x.boxes, y.boxes) for x, y in zip(a1, a2))
    assert any(not np.array_equal(x.boxes, y.boxes) or x.labels != y.labels for x, y in zip(a1, a3))
    n = t1.stats()["noise"]
    assert n["jittered"] > 0 and n["missed"] > 0 and n["wrong_label"] > 0
    assert n["jittered"] == t1.stats()["boxes_drawn"]
    for a in a1:
        b = a.boxes
        assert (b[:, 0] >= 0).all() and (b[:, 2] <= W).all() and (b[:, 1] >= 0).all() and (b[:, 3] <= H).all()
        assert (b[:, 2] >= b[:, 0]).all() and (b[:, 3] >= b[:, 1]).all()
        assert set(a.labels) <= {"mug", "book"}          # wrong labels come from the frame's other objects


def test_wrong_labels_come_from_the_allow_list():
    _, out = answers(TeacherConfig(wrong_label_prob=1.0, labels=("mug", "book", "phone")))
    assert all(lab in ("book", "phone") for lab in out[0].labels[:1])   # never the true "mug"
    assert all(a.labels[0] != "mug" and a.labels[1] != "book" for a in out)


def test_delay_answers_later_from_poll():
    clock = Clock()
    t = Teacher(TeacherConfig(delay=1.5), clock=clock)
    t.add_truth(gt(3))
    t.ask(req(3))
    assert t.poll() == [] and t.stats()["pending"] == 1
    clock.t += 1.0
    assert t.poll() == []
    clock.t += 0.6
    (a,) = t.poll()
    assert a.request_id == "ws-3" and t.stats()["noise"]["delayed"] == 1


def test_truth_arriving_after_the_request_is_waited_for():
    clock = Clock()
    t = Teacher(TeacherConfig(truth_wait=2.0), clock=clock)
    t.ask(req(9))
    assert t.poll() == []
    clock.t += 1.0
    t.add_truth(gt(9))
    assert [a.image_seq for a in t.poll()] == [9]


def test_no_truth_is_dropped_after_the_wait_and_logged(caplog):
    clock = Clock()
    t = Teacher(TeacherConfig(truth_wait=2.0, truth_frames=3), clock=clock)
    for s in range(10):
        t.add_truth(gt(s))                               # keeps 7, 8, 9 only
    t.ask(req(2))
    t.ask(req(12, rid="r12"))                            # its truth never comes
    clock.t += 1.9
    assert t.poll() == [] and t.stats()["pending"] == 2
    clock.t += 0.2
    with caplog.at_level("WARNING", logger="r1det.refinement.teacher"):
        assert t.poll() == []
    st = t.stats()
    assert st["dropped"]["no_truth"] == 2 and st["pending"] == 0 and st["truth"]["evicted"] == 7
    assert st["truth"]["kept"] == 3 and st["images_annotated"] == 0
    assert "frame 2 dropped: its truth was evicted: only frames 7..9 are kept (truth_frames 3)" in caplog.text
    assert "frame 12 dropped: no truth came for it within 2 s (newest frame 9)" in caplog.text


def test_by_default_an_ask_two_minutes_late_is_still_answered():
    """An ask can come long after its frame (a busy machine, asks queued while a human answers): the truth of
    the last two minutes at 30 frames/s is kept, the tracker's time-out for a human answer."""
    t = Teacher()
    for s in range(3700):
        t.add_truth(gt(s))
    t.ask(req(3700 - 3600))
    assert [a.image_seq for a in t.poll()] == [100]
    assert t.stats()["truth"]["kept"] == 3600


def test_bad_and_duplicate_requests_are_dropped():
    t = Teacher(TeacherConfig(delay=5.0))
    t.add_truth(gt(1))
    t.ask(req(1, rid=""))                                # no request id
    t.ask(AnnotationRequest(seq=1, request_id="x", image=Image(seq=1)))  # no image
    t.ask(req(1, rid="a"))
    t.ask(req(1, rid="a"))                               # same id still pending
    st = t.stats()
    assert st["dropped"] == {"no_truth": 0, "bad_request": 2, "duplicate": 1, "total": 3} and st["pending"] == 1


@pytest.mark.parametrize("kw", [dict(noise=-1.0), dict(miss_prob=1.5), dict(delay=float("nan")),
                                dict(labels=("soda can",)), dict(truth_frames=0)])
def test_bad_settings_are_refused(kw):
    with pytest.raises(ValueError):
        TeacherConfig(**kw)
