"""The annotation tracker's policies on fixed synthetic frames (coloured rectangles moving on a plain
background, drawn with numpy) and an injected clock: one test per quality cause, the human-ask queue,
pause/resume, asks that come before their frame, and the validation of humans' answers."""
from __future__ import annotations

import numpy as np
import pytest

from r1det.boxes import iou
from r1det.bus import Annotation, AnnotationRequest, Image
from r1det.refinement.cvtrackers import ALGORITHMS, CvTrack, available_algorithms
from r1det.refinement.tracking import AnnotationTracker, TrackerConfig, check_boxes, quality_cause
from tests.helpers import Clock

W, H = 320, 240
LABELS = ["mug_1", "book_2"]


def truth(t: int) -> np.ndarray:
    """The two rectangles' boxes at frame t (xyxy pixels): the red one moves right, the blue one left."""
    return np.array([[40 + 2 * t, 60, 80 + 2 * t, 100], [220 - 2 * t, 140, 260 - 2 * t, 170]], np.float32)


def scene(t: int, hide: tuple[int, ...] = ()) -> np.ndarray:
    """RGB uint8 [240, 320, 3]: grey background, the rectangles of :func:`truth` (some hidden), each
    with a darker stripe so the trackers have texture to hold."""
    img = np.full((H, W, 3), 110, np.uint8)
    for k, (x1, y1, x2, y2) in enumerate(truth(t).astype(int)):
        if k in hide:
            continue
        img[y1:y2, x1:x2] = (200, 40, 40) if k == 0 else (40, 60, 210)
        img[y1 + 8:y1 + 14, x1:x2] = (60, 20, 20) if k == 0 else (20, 20, 90)
    return img


def ask(seq: int, img: np.ndarray | None = None, rid: str | None = None) -> AnnotationRequest:
    image = Image.rgb(scene(seq) if img is None else img, seq=seq, stamp=float(seq))
    return AnnotationRequest(seq=seq, stamp=float(seq), request_id=rid or f"ws-{seq}", image=image,
                             boxes=truth(seq)[:1] + 3, labels=["mug_1"], scores=[0.2], reason="low_score: 0.2")


def answer(req: AnnotationRequest, boxes=None, labels=None, annotator: str = "teacher") -> Annotation:
    return Annotation(request_id=req.request_id, image_seq=req.seq,
                      boxes=truth(req.seq) if boxes is None else boxes,
                      labels=list(LABELS) if labels is None else labels, annotator=annotator)


@pytest.fixture
def clock():
    return Clock(100.0)


def make(clock, **cfg) -> AnnotationTracker:
    tr = AnnotationTracker(TrackerConfig(**cfg), clock=clock)
    tr.propagate()
    return tr


def started(clock, **cfg) -> AnnotationTracker:
    """A tracker whose tracks a human initialised on frame 0 (the two rectangles)."""
    tr = make(clock, **cfg)
    tr.on_frame(0, scene(0))
    out = tr.on_ask(ask(0))
    assert out.asks[0].reason == "no_tracks"
    out = tr.on_reply(answer(ask(0)))
    assert out.exploration == [["resume"]]
    return tr


class ScriptedTrack:
    """A Track whose updates return the boxes of a script (one per call), to make a box leave or collapse."""

    def __init__(self, script: list[tuple[bool, list[float]]]) -> None:
        self.script = list(script)

    def init(self, image, box) -> bool:
        return True

    def update(self, image):
        ok, box = self.script.pop(0)
        return ok, np.asarray(box, np.float64)


# ---------------------------------------------------------------- the OpenCV trackers
def test_the_build_has_the_usual_trackers_and_refuses_others():
    names = available_algorithms()
    assert {"csrt", "kcf", "mil"} <= set(names) and set(names) <= set(ALGORITHMS)
    with pytest.raises(ValueError, match="not available"):
        CvTrack("nano")


@pytest.mark.parametrize("algorithm", ["kcf", "csrt", "mosse"])
def test_an_opencv_track_follows_a_moving_rectangle(algorithm):
    t = CvTrack(algorithm)
    assert t.init(scene(0), truth(0)[0])
    for k in range(1, 6):
        ok, box = t.update(scene(k))
    assert ok and iou([box], truth(5)[:1])[0, 0] > 0.6


# ---------------------------------------------------------------- quality causes
def test_no_tracks_sends_the_ask_to_a_human_and_pauses(clock):
    tr = make(clock)
    tr.on_frame(0, scene(0))
    out = tr.on_ask(ask(0))
    assert not out.annotations and len(out.asks) == 1
    h = out.asks[0]
    assert (h.request_id, h.seq, h.reason, h.image.seq) == ("ws-0", 0, "no_tracks", 0)
    assert h.labels == ["mug_1"] and np.allclose(h.boxes, truth(0)[:1] + 3)  # the detector's guess
    assert out.exploration == [["pause", "no_tracks"]]
    s = tr.stats()
    assert s["sent_to_human"] == 1 and s["by_cause"]["no_tracks"] == 1 and s["pending"]["request_id"] == "ws-0"


def test_a_human_answer_starts_tracks_that_answer_the_next_asks(clock):
    tr = make(clock)
    tr.on_frame(0, scene(0))
    req = ask(0)
    tr.on_ask(req)
    out = tr.on_reply(answer(req))
    fwd = out.annotations[0]
    assert fwd.annotator == "teacher" and fwd.image is req.image and fwd.image_seq == 0
    assert np.allclose(fwd.boxes, truth(0)) and fwd.labels == LABELS
    assert out.exploration == [["resume"]] and not out.asks
    for t in range(1, 6):
        assert not tr.on_frame(t, scene(t))
    out = tr.on_ask(ask(5))
    a = out.annotations[0]
    assert (a.annotator, a.request_id, a.image_seq, a.image) == ("tracker", "ws-5", 5, None)
    assert a.labels == LABELS and (np.diag(iou(a.boxes, truth(5))) > 0.7).all()
    assert not out.asks and not out.exploration
    s = tr.stats()
    assert s["answered_by_tracker"] == 1 and s["human_answers"] == 1 and s["frames_tracked"] == 6


def test_a_failed_opencv_update_sends_the_ask_to_a_human(clock):
    tr = started(clock)
    tr.on_frame(1, scene(1))
    tr.on_frame(2, scene(2, hide=(0,)))  # the red rectangle vanishes: KCF loses it
    out = tr.on_ask(ask(2))
    assert out.asks[0].reason == "track_failed" and out.exploration == [["pause", "track_failed"]]
    assert out.asks[0].labels == ["book_2"]  # the best guess: the track that still holds
    assert tr.stats()["failed_tracks"] == 1 and tr.stats()["by_cause"]["track_failed"] == 1


def _scripted(clock, script):
    tracks = iter([ScriptedTrack(script), ScriptedTrack([(True, list(truth(k)[1])) for k in range(1, 4)])])
    tr = AnnotationTracker(TrackerConfig(), clock=clock, track_factory=lambda name: next(tracks))
    tr.propagate()
    tr.on_frame(0, scene(0))
    tr.on_ask(ask(0))
    tr.on_reply(answer(ask(0)))
    return tr


def test_a_box_that_leaves_the_image_fails_its_track(clock):
    tr = _scripted(clock, [(True, [250, 60, 290, 100]), (True, [300, 60, 340, 100])])  # then 20 of 40 px inside
    tr.on_frame(1, scene(1))
    assert tr.on_ask(ask(1)).annotations  # still inside: answered
    tr.on_frame(2, scene(2))
    # 20 of 40 px inside is 0.5: holds; the next step leaves
    assert tr.stats()["failed_tracks"] == 0
    tr2 = _scripted(clock, [(True, [305, 60, 345, 100])])  # 15 of 40 px inside: left the image
    tr2.on_frame(1, scene(1))
    assert tr2.on_ask(ask(1)).asks[0].reason == "track_failed"


def test_a_collapsed_box_fails_its_track(clock):
    tr = _scripted(clock, [(True, [50, 60, 53, 100])])  # 3 px wide
    tr.on_frame(1, scene(1))
    out = tr.on_ask(ask(1))
    assert out.asks[0].reason == "track_failed" and tr.stats()["track_failures"] == 1


def test_two_boxes_of_different_labels_overlapping_ask_a_human(clock):
    tr = make(clock)
    tr.on_frame(0, scene(0))
    tr.on_ask(ask(0))
    boxes = np.array([[40, 60, 80, 100], [42, 60, 82, 100]], np.float32)  # IoU 0.905
    tr.on_reply(answer(ask(0), boxes=boxes))
    tr.on_frame(1, scene(0))
    assert tr.on_ask(ask(1, scene(0))).asks[0].reason == "overlap"
    # the same boxes with one label are one object seen twice: no overlap
    same = make(Clock())
    same.on_frame(0, scene(0))
    same.on_ask(ask(0))
    same.on_reply(answer(ask(0), boxes=boxes, labels=["mug_1", "mug_1"]))
    same.on_frame(1, scene(0))
    assert same.on_ask(ask(1, scene(0))).annotations


def test_tracks_older_than_max_time_ask_a_human(clock):
    tr = started(clock, max_time=20.0)
    clock.t += 19.0
    tr.on_frame(1, scene(1))
    assert tr.on_ask(ask(1)).annotations
    clock.t += 2.0
    tr.on_frame(2, scene(2))
    out = tr.on_ask(ask(2))
    assert out.asks[0].reason == "too_old" and tr.stats()["by_cause"]["too_old"] == 1


def test_quality_cause_order_and_empty_input():
    from r1det.refinement.tracking import FrameTracks

    def ft(boxes, labels, failed, age=0.0):
        return FrameTracks(0, np.asarray(boxes, np.float32).reshape(-1, 4), labels, np.asarray(failed, bool), age)
    assert quality_cause(None, 0.7, 20) == "no_tracks"
    assert quality_cause(ft([], [], []), 0.7, 20) == "no_tracks"
    both = [[0, 0, 10, 10], [0, 0, 10, 10]]
    assert quality_cause(ft(both, ["a", "b"], [True, False], 30), 0.7, 20) == "track_failed"
    assert quality_cause(ft(both, ["a", "b"], [False, False], 30), 0.7, 20) == "overlap"
    assert quality_cause(ft(both, ["a", "a"], [False, False], 30), 0.7, 20) == "too_old"
    assert quality_cause(ft(both, ["a", "a"], [False, False], 5), 0.7, 20) is None
    assert quality_cause(ft(both, ["a", "a"], [False, False], 30), 0.7, 20, unseen=1) == "too_old"
    assert quality_cause(ft(both, ["a", "a"], [False, False], 5), 0.7, 20, unseen=1) == "unseen"
    assert quality_cause(ft(both, ["a", "a"], [False, False], 30), 0.7, 20, drifted=1) == "too_old"
    assert quality_cause(ft(both, ["a", "a"], [False, False], 5), 0.7, 20, unseen=1, drifted=1) == "drift"


def test_a_sure_detector_box_no_track_covers_asks_a_human_with_it_in_the_guess(clock):
    tr = started(clock, unseen_score=0.3, unseen_iou=0.3, unseen_asks=1)
    tr.on_frame(1, scene(1))
    new_object = np.array([[150, 20, 190, 50]], np.float32)  # where neither rectangle is
    out = tr.on_ask(AnnotationRequest(seq=1, stamp=1.0, request_id="ws-1", image=Image.rgb(scene(1), seq=1),
                                      boxes=new_object, labels=["cup_3"], scores=[0.6], reason="low_box"))
    guess = out.asks[0]
    assert guess.reason == "unseen" and out.exploration == [["pause", "unseen"]]
    assert guess.labels == [*LABELS, "cup_3"] and np.allclose(guess.boxes[2], new_object[0])
    assert list(guess.scores) == pytest.approx([1.0, 1.0, 0.6])
    assert tr.stats()["by_cause"]["unseen"] == 1


@pytest.mark.parametrize("label, score, shift, answered", [
    ("cup_3", 0.6, 200, False),   # a sure box of an untracked label, off every track: a new object
    ("cup_3", 0.29, 200, True),   # not sure enough
    ("cup_3", 0.6, 3, True),      # on a track (shifted 3 px): that object under another name
    ("mug_1", 0.6, 200, True),    # a tracked label elsewhere: a look-alike or a false positive, not new
])
def test_the_unseen_check_wants_a_sure_box_of_a_new_label_off_every_track(clock, label, score, shift, answered):
    tr = started(clock, unseen_score=0.3, unseen_iou=0.3, unseen_asks=1)
    tr.on_frame(1, scene(1))
    box = truth(1)[:1] + np.float32([shift, 0, shift, 0])
    out = tr.on_ask(AnnotationRequest(seq=1, stamp=1.0, request_id="ws-1", image=Image.rgb(scene(1), seq=1),
                                      boxes=np.minimum(box, W - 1), labels=[label], scores=[score], reason="x"))
    assert bool(out.annotations) is answered and bool(out.asks) is not answered


def test_a_label_the_human_left_out_although_the_detector_was_sure_asks_no_more(clock):
    """The first answer omits cup_3, which the detector saw at 0.6 on the asked frame: refuted until stop."""
    tr = make(clock)
    tr.on_frame(0, scene(0))
    sure_cup = dict(boxes=[[150, 20, 190, 50]], labels=["cup_3"], scores=[0.6], reason="x")
    first = AnnotationRequest(seq=0, stamp=0.0, request_id="ws-0", image=Image.rgb(scene(0), seq=0), **sure_cup)
    assert tr.on_ask(first).asks[0].reason == "no_tracks"
    tr.on_reply(answer(first))
    assert tr.stats()["refuted"] == ["cup_3"]
    tr.on_frame(1, scene(1))
    out = tr.on_ask(AnnotationRequest(seq=1, stamp=1.0, request_id="ws-1", image=Image.rgb(scene(1), seq=1),
                                      **sure_cup))
    assert out.annotations and not out.asks
    tr.stop()
    assert tr.stats()["refuted"] == []


def test_with_unseen_asks_a_label_must_be_unseen_in_that_many_asks_in_a_row(clock):
    """unseen_asks 2: a distractor whose name flickers (cup_3, then bottle_2) asks nobody; a new object that
    keeps its name asks at its second ask in a row; a human answer starts the count again."""
    tr = started(clock, unseen_asks=2)
    off_tracks = [[150, 20, 190, 50]]

    def sure(seq: int, label: str) -> AnnotationRequest:
        tr.on_frame(seq, scene(seq))
        return AnnotationRequest(seq=seq, stamp=float(seq), request_id=f"ws-{seq}",
                                 image=Image.rgb(scene(seq), seq=seq), boxes=off_tracks, labels=[label], scores=[0.6],
                                 reason="x")
    for seq, label in enumerate(("cup_3", "bottle_2", "cup_3"), start=1):
        assert tr.on_ask(sure(seq, label)).annotations  # never twice in a row
    out = tr.on_ask(sure(4, "cup_3"))
    assert out.asks[0].reason == "unseen" and out.asks[0].labels[-1] == "cup_3"
    tr.on_reply(answer(out.asks[0]))
    assert tr.on_ask(sure(5, "bottle_2")).annotations  # the count starts again after the answer
    with pytest.raises(ValueError, match="unseen_asks"):
        TrackerConfig(unseen_asks=0)


def test_check_unseen_false_turns_the_check_off_and_a_score_must_be_finite(clock):
    tr = started(clock, check_unseen=False)
    tr.on_frame(1, scene(1))
    out = tr.on_ask(AnnotationRequest(seq=1, stamp=1.0, request_id="ws-1", image=Image.rgb(scene(1), seq=1),
                                      boxes=[[150, 20, 190, 50]], labels=["cup_3"], scores=[5.0], reason="x"))
    assert out.annotations and not out.asks
    with pytest.raises(ValueError, match="unseen_score"):
        TrackerConfig(unseen_score=float("nan"))
    with pytest.raises(ValueError, match="unseen_iou"):
        TrackerConfig(unseen_iou=1.0)


def started_agreeing(clock, first_shift: float = 3, **cfg) -> AnnotationTracker:
    """A tracker started on frame 0 by a human whose mug_1 box the detector's sure box on that frame
    overlapped (shifted ``first_shift`` px: 3 agrees, 25 does not)."""
    tr = make(clock, **{"check_unseen": False, "check_drift": True, **cfg})
    tr.on_frame(0, scene(0))
    first = AnnotationRequest(seq=0, stamp=0.0, request_id="ws-0", image=Image.rgb(scene(0), seq=0),
                              boxes=truth(0)[:1] + np.float32([first_shift, 0, first_shift, 0]), labels=["mug_1"],
                              scores=[0.6], reason="x")
    assert tr.on_ask(first).asks[0].reason == "no_tracks"
    tr.on_reply(answer(first))
    return tr


@pytest.mark.parametrize("label, score, shift, first_shift, answered", [
    ("mug_1", 0.6, 25, 3, False),    # a sure box of the track's label, overlapping it by IoU 0.23: drifted
    ("mug_1", 0.4, 25, 3, True),     # not sure enough
    ("mug_1", 0.6, 5, 3, True),      # IoU 0.78: on the track
    ("mug_1", 0.6, 200, 3, True),    # not overlapping: a look-alike elsewhere says nothing of the track
    ("book_2", 0.6, 25, 3, True),    # another label: not this track's object
    ("mug_1", 0.6, 25, 25, True),    # the detector drew this object otherwise than the human from the start
])
def test_a_sure_detector_box_of_the_tracks_label_off_its_box_asks_a_human(clock, label, score, shift, first_shift,
                                                                          answered):
    tr = started_agreeing(clock, first_shift)
    tr.on_frame(1, scene(1))
    box = np.minimum(truth(1)[:1] + np.float32([shift, 0, shift, 0]), W - 1)
    out = tr.on_ask(AnnotationRequest(seq=1, stamp=1.0, request_id="ws-1", image=Image.rgb(scene(1), seq=1),
                                      boxes=box, labels=[label], scores=[score], reason="x"))
    assert bool(out.annotations) is answered and bool(out.asks) is not answered
    if not answered:
        guess = out.asks[0]
        assert guess.reason == "drift" and tr.stats()["by_cause"]["drift"] == 1
        assert guess.labels == LABELS and np.allclose(guess.boxes[0], box[0])  # the detector's box in the guess
        assert iou(guess.boxes[1:], truth(1)[1:])[0, 0] > 0.8                    # the other track's own box


def test_check_drift_false_turns_the_drift_check_off_and_its_settings_are_checked(clock):
    tr = started_agreeing(clock, check_drift=False)
    tr.on_frame(1, scene(1))
    out = tr.on_ask(AnnotationRequest(seq=1, stamp=1.0, request_id="ws-1", image=Image.rgb(scene(1), seq=1),
                                      boxes=truth(1)[:1] + np.float32([25, 0, 25, 0]), labels=["mug_1"],
                                      scores=[0.9], reason="x"))
    assert out.annotations and not out.asks
    with pytest.raises(ValueError, match="drift_iou"):
        TrackerConfig(drift_iou=0.0)
    with pytest.raises(ValueError, match="drift_score"):
        TrackerConfig(drift_score=float("inf"))


# ---------------------------------------------------------------- one human ask at a time
def test_asks_while_a_human_ask_is_pending_are_queued_then_answered_by_the_new_tracks(clock):
    tr = make(clock)
    tr.on_frame(0, scene(0))
    first = tr.on_ask(ask(0))
    assert first.exploration == [["pause", "no_tracks"]]
    for t in (1, 2, 3):
        tr.on_frame(t, scene(t))
        assert not tr.on_ask(ask(t))  # queued: no second human ask, no second pause
    s = tr.stats()
    assert s["queued"] == 3 and s["frames_kept_while_waiting"] == 3 and s["sent_to_human"] == 1
    out = tr.on_reply(answer(ask(0)))
    assert [a.annotator for a in out.annotations] == ["teacher", "tracker", "tracker", "tracker"]
    assert [a.image_seq for a in out.annotations] == [0, 1, 2, 3]
    assert (np.diag(iou(out.annotations[3].boxes, truth(3))) > 0.7).all()  # re-tracked from frame 0
    assert out.exploration == [["resume"]] and tr.stats()["queued"] == 0


def test_a_queued_ask_that_needs_the_human_keeps_the_exploration_paused(clock):
    tr = make(clock)
    tr.on_frame(0, scene(0))
    tr.on_ask(ask(0))
    tr.on_frame(1, scene(1))
    tr.on_frame(2, scene(2, hide=(0,)))  # the red rectangle vanishes (as in the track_failed test)
    tr.on_ask(ask(2, scene(2, hide=(0,))))
    out = tr.on_reply(answer(ask(0)))
    assert [a.annotator for a in out.annotations] == ["teacher"]
    assert out.asks[0].request_id == "ws-2" and out.asks[0].reason == "track_failed"
    assert out.exploration == []  # still paused: neither resume nor a second pause
    assert tr.stats()["pending"]["request_id"] == "ws-2"


def test_a_human_ask_times_out_and_its_late_answer_is_ignored(clock):
    tr = make(clock, human_timeout=30.0)
    tr.on_frame(0, scene(0))
    req = ask(0)
    tr.on_ask(req)
    tr.on_frame(1, scene(1))
    tr.on_ask(ask(1))
    clock.t += 29.0
    assert not tr.tick()
    clock.t += 2.0
    out = tr.tick()
    assert out.exploration == [["resume"]] and not out.asks and out.withdrawn == [req.request_id]
    s = tr.stats()
    assert s["timed_out"] == 1 and s["pending"] is None and s["dropped"]["queued_withdrawn"] == 1
    assert s["frames_tracked"] == 2  # the kept frame was tracked once the wait ended
    assert not tr.on_reply(answer(req))
    assert tr.stats()["dropped"]["reply_withdrawn"] == 1 and tr.stats()["tracks"] == 0


def test_interrupt_withdraws_and_resumes_and_stop_ends_propagation(clock):
    tr = make(clock)
    tr.on_frame(0, scene(0))
    req = ask(0)
    tr.on_ask(req)
    out = tr.interrupt()
    assert out.exploration == [["resume"]] and out.withdrawn == [req.request_id]  # off the annotator's pages
    assert not tr.interrupt()  # nothing pending: nothing to say
    assert not tr.on_reply(answer(req)) and tr.stats()["dropped"]["reply_withdrawn"] == 1
    tr.on_ask(ask(0, rid="ws-0b"))
    out = tr.stop()
    assert out.exploration == [["resume"]] and out.withdrawn == ["ws-0b"] and not tr.propagating
    assert not tr.on_ask(ask(1)) and not tr.on_frame(1, scene(1))
    s = tr.stats()
    assert s["dropped"]["ask_not_propagating"] == 1 and s["dropped"]["frame_not_propagating"] == 1
    assert s["withdrawn"] == 2 and s["tracks"] == 0


# ---------------------------------------------------------------- asks before their frame
def test_an_ask_before_its_frame_is_held_until_the_frame_is_tracked(clock):
    tr = started(clock)
    assert not tr.on_ask(ask(2))  # frame 2 not seen yet
    assert tr.stats()["held"] == 1
    assert not tr.on_frame(1, scene(1))
    out = tr.on_frame(2, scene(2))
    assert out.annotations[0].request_id == "ws-2" and out.annotations[0].image_seq == 2
    assert tr.stats()["held"] == 0 and tr.stats()["held_own_image"] == 0


def test_a_lost_frame_is_replaced_by_the_asks_own_image(clock):
    tr = started(clock)
    tr.on_frame(1, scene(1))
    tr.on_ask(ask(2))
    out = tr.on_frame(3, scene(3))  # frame 2 never came: the ask's image is tracked as frame 2 first
    assert [a.image_seq for a in out.annotations] == [2]
    assert tr.stats()["frames_tracked"] == 4 and tr.stats()["last_tracked"] == 3
    assert not tr.on_frame(2, scene(2)) and tr.stats()["dropped"]["frame_stale"] == 1


def test_an_ask_held_too_long_is_tracked_on_its_own_image(clock):
    tr = started(clock, hold_timeout=2.0)
    tr.on_ask(ask(1))
    clock.t += 1.0
    assert not tr.tick()
    clock.t += 1.5
    out = tr.tick()
    assert out.annotations[0].image_seq == 1 and tr.stats()["held_own_image"] == 1


def test_an_ask_for_a_frame_older_than_the_history_goes_to_a_human(clock):
    tr = started(clock, history=4)
    for t in range(1, 8):
        tr.on_frame(t, scene(t))
    out = tr.on_ask(ask(1))
    assert out.asks[0].reason == "no_tracks" and tr.stats()["frame_missing"] == 1


# ---------------------------------------------------------------- bad input
def test_bad_answers_are_dropped_and_counted_and_the_ask_stays_pending(clock):
    tr = make(clock)
    tr.on_frame(0, scene(0))
    req = ask(0)
    tr.on_ask(req)
    bad = {
        "reply_unknown": [Annotation(request_id="ws-99", image_seq=0, boxes=truth(0), labels=LABELS,
                                     annotator="teacher")],
        "reply_bad": [answer(req, boxes=np.array([[300, 10, 330, 50]], np.float32), labels=["mug_1"]),  # outside
                      answer(req, labels=["my mug", "book_2"]),                                      # space
                      answer(req, labels=["-mug", "book_2"]),
                      Annotation(request_id="ws-0", image_seq=7, boxes=truth(0), labels=LABELS,
                                 annotator="teacher"),                                            # other frame
                      answer(req, annotator="tracker")],
    }
    k_mismatch = answer(req)
    k_mismatch.labels = ["mug_1"]  # 2 boxes, 1 label (decode refuses it; a library caller might not)
    nan = answer(req)
    nan.boxes = nan.boxes.copy()
    nan.boxes[0, 0] = np.nan
    bad["reply_bad"] += [k_mismatch, nan]
    for msgs in bad.values():
        for m in msgs:
            assert not tr.on_reply(m)
    s = tr.stats()
    assert s["dropped"]["reply_unknown"] == 1 and s["dropped"]["reply_bad"] == 7
    assert s["pending"]["request_id"] == "ws-0" and s["human_answers"] == 0
    assert tr.on_reply(answer(req)).exploration == [["resume"]]
    assert not tr.on_reply(answer(req)) and tr.stats()["dropped"]["reply_unknown"] == 2  # answered already


def test_an_empty_answer_is_valid_and_leaves_no_tracks(clock):
    tr = make(clock)
    tr.on_frame(0, scene(0))
    tr.on_ask(ask(0))
    out = tr.on_reply(answer(ask(0), boxes=np.zeros((0, 4), np.float32), labels=[]))
    assert out.annotations[0].labels == [] and out.exploration == [["resume"]]
    tr.on_frame(1, scene(1))
    assert tr.on_ask(ask(1)).asks[0].reason == "no_tracks"


def test_bad_asks_are_dropped_and_counted(clock):
    tr = make(clock)
    tr.on_frame(0, scene(0))
    tr.on_ask(ask(0))
    tr.interrupt()
    assert not tr.on_ask(ask(0))  # the same id again
    assert not tr.on_ask(ask(0, rid=""))
    depth = ask(0, rid="ws-d")
    depth.image = Image.depth(np.ones((H, W), np.float32), seq=0)
    assert not tr.on_ask(depth)
    s = tr.stats()["dropped"]
    assert s["ask_bad_id"] == 2 and s["ask_bad_image"] == 1


def test_check_boxes_rules():
    assert check_boxes(np.zeros((0, 4)), [], W, H) is None
    assert check_boxes(np.array([[0, 0, 320, 240]]), ["a"], W, H) is None
    assert check_boxes(np.array([[-0.5, 0, 320.5, 240]]), ["a"], W, H) is None  # within the 1 px tolerance
    assert "outside" in check_boxes(np.array([[-5, 0, 20, 20]]), ["a"], W, H)
    assert "x1 < x2" in check_boxes(np.array([[20, 0, 20, 20]]), ["a"], W, H)
    assert "labels" in check_boxes(np.array([[0, 0, 20, 20]]), ["a" * 65], W, H)
    assert "2 boxes but 1 labels" in check_boxes(np.zeros((2, 4)) + [0, 0, 1, 1], ["a"], W, H)


def test_bad_config_is_refused():
    for bad in ({"max_time": 0}, {"overlap_iou": 1.5}, {"history": 0}, {"algorithm": "K C F"}):
        with pytest.raises(ValueError):
            TrackerConfig(**bad)
