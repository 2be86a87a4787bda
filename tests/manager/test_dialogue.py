"""The dialogue: what the manager asks each module and what the robot says, for every sentence;
polling the detector to end the training states; failures of the modules."""
from __future__ import annotations

import numpy as np
import pytest

from r1det.bus import Detections
from r1det.manager.dialogue import Dialogue, DialogueConfig, Reply
from r1det.manager.grammar import Grammar
from tests.helpers import Clock
from tests.manager.fakes import RecordingServices


class Rig:
    def __init__(self, **cfg) -> None:
        self.services = RecordingServices()
        self.clock = Clock()
        self.dets: Detections | None = None
        self.d = Dialogue(self.services, lambda: self.dets, DialogueConfig(**cfg), clock=self.clock)

    def see(self, boxes, labels, scores=None, classes=None, age=0.0, size=(0, 0)) -> None:
        self.dets = Detections(stamp=self.clock.t - age, boxes=np.asarray(boxes, np.float32).reshape(-1, 4),
                               scores=scores if scores is not None else [0.8] * len(labels), labels=labels,
                               classes=classes if classes is not None else sorted(set(labels)),
                               width=size[0], height=size[1])


@pytest.fixture
def rig():
    return Rig(poll_period=0.5)


def test_training_asks_detector_and_gaze_then_polls_until_done(rig):
    d, s = rig.d, rig.services
    assert d.handle("Have a look at this mug!") == Reply(True, "Let me have a look at the mug")
    assert s.sent("detector") == ["train mug"] and s.sent("gaze") == ["track-blob"]
    assert d.state == "supervised_train" and d.training == "mug"
    s.detector_status = {"state": "train", "last_trained": ""}
    d.poll()
    assert d.state == "supervised_train"
    polls = s.calls.count(("detector", "status"))
    d.poll()  # within poll_period: no new poll
    assert s.calls.count(("detector", "status")) == polls
    s.detector_status = {"state": "inference", "last_trained": "mug", "classes": ["mug"]}
    rig.clock.t += 0.6
    d.poll()
    assert d.state == "inference" and d.training is None
    assert d.take_spoken() == ["Let me have a look at the mug", "Excellent, now I know the mug"]
    assert s.sent("gaze") == ["track-blob"] and d.known == ["mug"]  # still looking at the object in the hand


def test_training_that_ends_with_another_label_is_reported(rig):
    rig.d.handle("train cup")
    rig.services.detector_status = {"state": "inference", "last_trained": "mug"}
    rig.d.poll()
    assert rig.d.state == "inference"
    assert rig.d.last_reply == Reply(False, "Sorry, I could not learn the cup")


def test_training_times_out():
    d = Rig(poll_period=0.0, train_timeout=10.0)
    d.d.handle("train cup")
    d.services.detector_status = {"state": "train"}
    d.d.poll()
    assert d.d.state == "supervised_train"
    d.clock.t += 11
    d.d.poll()
    assert d.d.state == "inference" and d.d.last_reply.text == "Sorry, I could not learn the cup"
    assert "took over 10 s" in d.d.warnings[-1]


def test_detector_lost_while_training():
    d = Rig(poll_period=0.0, max_poll_failures=3)
    d.d.handle("train cup")
    d.services.absent.add("detector")
    for _ in range(2):
        d.d.poll()
    assert d.d.state == "supervised_train"
    d.d.poll()
    assert d.d.state == "inference"
    assert d.d.last_reply == Reply(False, "I lost contact with the detector, so I stopped")


def test_training_fails_clearly_when_the_detector_is_absent_or_refuses(rig):
    d, s = rig.d, rig.services
    s.absent.add("detector")
    r = d.handle("train mug")
    assert r == Reply(False, "Sorry, the detector is not running (no RPC port for the detector)")
    assert d.state == "inference" and s.sent("gaze") == []
    s.absent.clear()
    s.refuse["train mug"] = "no images yet"
    assert d.handle("train mug").text == "Sorry, the detector refused 'train mug': no images yet"
    assert d.state == "inference"


def test_training_goes_on_without_the_gaze_and_warns(rig):
    rig.services.absent.add("gaze")
    assert rig.d.handle("train mug").ok and rig.d.state == "supervised_train"
    assert "gaze is not running" in rig.d.warnings[-1]


def test_forget_known_unknown_and_all(rig):
    d, s = rig.d, rig.services
    rig.see([[0, 0, 10, 10]], ["cup"], classes=["cup", "mug"])
    assert d.handle("forget the book") == Reply(False, "I don't know the book")
    assert s.sent("detector") == []
    assert d.handle("forget mug") == Reply(True, "Ok, I forgot the mug")
    assert s.sent("detector") == ["forget mug"]
    assert d.handle("forget all objects") == Reply(True, "Ok, I forgot all the objects")
    assert s.sent("detector")[-1] == "forget all"


def test_forget_without_knowing_the_classes_asks_the_detector(rig):
    rig.services.refuse["forget book"] = "unknown class book"
    assert rig.d.handle("forget book").text == "Sorry, the detector refused 'forget book': unknown class book"


def test_what_is_this(rig):
    d = rig.d
    assert d.handle("what is this").text == "I cannot see anything: no detections are coming"
    rig.see([[140, 100, 180, 140], [150, 110, 170, 130], [0, 0, 30, 30]], ["mug", "cup", "book"],
            scores=[0.6, 0.7, 0.99])
    assert d.handle("What's this?") == Reply(True, "It is the cup")  # the book is more confident but far
    rig.see([[0, 0, 30, 30]], ["book"])
    assert d.handle("what is this") == Reply(True, "I don't know")
    rig.see(np.zeros((0, 4)), [], classes=["book"])  # no detections at all
    assert d.handle("what is this") == Reply(True, "I don't know")
    rig.see([[140, 100, 180, 140]], ["mug"], age=5.0)  # stale
    assert not d.handle("what is this").ok


def test_a_slow_stream_is_not_a_stopped_one():
    """The module tells the dialogue when the latest detections arrived: a frame 5 s old that arrived now
    (a busy machine's latency) is seen; one that arrived 5 s ago means the stream stopped."""
    clock = Clock()
    arrived = {"t": clock.t}
    dets = Detections(stamp=clock.t - 5.0, boxes=np.asarray([[140, 100, 180, 140]], np.float32), scores=[0.8],
                      labels=["mug"], classes=["mug"])
    d = Dialogue(RecordingServices(), lambda: dets, DialogueConfig(), clock=clock, received=lambda: arrived["t"])
    assert d.handle("what is this") == Reply(True, "It is the mug")
    clock.t += 5.0  # nothing arrived since
    assert d.handle("what is this").text == "I cannot see anything: no detections are coming"


def test_where_is(rig):
    d = rig.d
    rig.see([[10, 50, 60, 90], [250, 50, 300, 90], [140, 50, 180, 90]], ["mug", "cup", "book"],
            classes=["mug", "cup", "book", "toy"])
    assert d.handle("where is the mug").text == "The mug is on the left"
    assert d.handle("where's the cup?").text == "The cup is on the right"
    assert d.handle("where is the book").text == "The book is in front of me"
    assert d.handle("where is the toy") == Reply(True, "I cannot see the toy")
    assert d.handle("where is the phone") == Reply(False, "I don't know the phone")


def test_the_image_size_comes_with_the_detections(rig):
    """At 640x480 the centre is (319.5, 239.5): a box there is "this", and u = 300 is the middle third.
    Without a size (an older sender) the configured 320x240 is assumed."""
    d = rig.d
    rig.see([[300, 220, 340, 260]], ["mug"], size=(640, 480))
    assert d.handle("what is this") == Reply(True, "It is the mug")
    assert d.handle("where is the mug").text == "The mug is in front of me"
    rig.see([[300, 220, 340, 260]], ["mug"])
    assert d.handle("what is this") == Reply(True, "I don't know")
    assert d.handle("where is the mug").text == "The mug is on the right"


def test_gaze_sentences(rig):
    d, s = rig.d, rig.services
    rig.see([[10, 50, 60, 90]], ["mug"])
    assert d.handle("look at the mug") == Reply(True, "Ok, I look at the mug")
    assert d.handle("look around") == Reply(True, "Ok, I look around")
    assert d.handle("return to home position") == Reply(True, "Ok, I return to my home position")
    assert d.handle("see you soon") == Reply(True, "See you soon")
    assert s.sent("gaze") == ["look mug", "look-around", "home", "home"]
    s.absent.add("gaze")
    assert d.handle("look around").text.startswith("Sorry, the gaze is not running")


def test_not_understood_lists_the_sentences(rig):
    r = rig.d.handle("dance")
    assert not r.ok and r.text.startswith("I did not understand 'dance'. I understand: have a look at")
    assert rig.d.take_spoken() == [r.text]
    assert r.line.startswith("fail I did not understand")


def test_grammar_events_must_exist_in_the_machine():
    g = Grammar.from_dict({"rule": [{"event": "fly", "patterns": ["fly"]}]})
    with pytest.raises(ValueError, match=r"grammar events \['fly'\]"):
        Dialogue(RecordingServices(), grammar=g)


def test_config_is_validated():
    for bad in ({"width": 0}, {"max_age": 0}, {"max_poll_failures": 0}, {"poll_period": -1}, {"update_timeout": 0},
                {"blob_gap": -1}, {"min_blob_overlap": 0}, {"min_blob_overlap": 1.5}):
        with pytest.raises(ValueError):
            DialogueConfig(**bad)


def test_annotation_sentences_go_to_the_page_in_any_state():
    sent: list[list[str]] = []
    d = Dialogue(RecordingServices(), annotate=sent.append)
    for state in ("inference", "weakly_supervised_train"):
        d.machine.set_state(state)
        assert d.handle("let me select one object") == Reply(True, "I select the next box")
        assert d.handle("it is a red mug") == Reply(True, "Ok, it is the red mug")
        assert d.handle("add one object") == Reply(True, "Draw the new box on the page")
        assert d.handle("delete it") == Reply(True, "I delete the box")
        assert d.handle("annotation completed") == Reply(True, "Thank you, I send the annotation")
        assert d.state == state
    assert sent == [["select"], ["label", "red_mug"], ["add"], ["delete"], ["done"]] * 2
