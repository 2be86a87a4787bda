"""'what is this' answered from the detections of the last second: a vote per frame, not one frame."""
from __future__ import annotations

import numpy as np

from r1det.bus import Detections
from r1det.manager.dialogue import Dialogue, DialogueConfig, Reply
from r1det.manager.scene import name_at_centre
from tests.helpers import Clock
from tests.manager.fakes import RecordingServices

W, H = 320, 240
CENTRE = [140, 100, 180, 140]
FAR = [0, 0, 30, 30]


def frame(*dets):
    """(boxes, scores, labels) of one frame from (box, label, score) triples."""
    return (np.asarray([d[0] for d in dets], np.float32).reshape(-1, 4), np.asarray([d[2] for d in dets], np.float32),
            [d[1] for d in dets])


def test_the_label_of_most_frames_wins():
    frames = [frame((CENTRE, "mug", 0.5)), frame((CENTRE, "cup", 0.9)), frame((CENTRE, "mug", 0.4))]
    assert name_at_centre(frames, W, H) == "mug"
    assert name_at_centre(frames[1:2], W, H) == "cup"  # one frame: that frame's answer


def test_nothing_at_the_centre_is_a_vote_too_and_ties_go_to_a_label_then_to_the_scores():
    nothing = frame((FAR, "book", 0.99))
    assert name_at_centre([nothing, nothing, frame((CENTRE, "mug", 0.5))], W, H) is None
    assert name_at_centre([nothing, frame((CENTRE, "mug", 0.5))], W, H) == "mug"
    assert name_at_centre([frame((CENTRE, "mug", 0.5)), frame((CENTRE, "cup", 0.6))], W, H) == "cup"
    assert name_at_centre([], W, H) is None
    assert name_at_centre([frame()], W, H) is None


def dets(stamp: float, *triples) -> Detections:
    boxes, scores, labels = frame(*triples)
    return Detections(stamp=stamp, image_seq=1, boxes=boxes, scores=scores, labels=labels, classes=["cup", "mug"])


def test_dialogue_answers_from_the_last_second_of_detections():
    clock = Clock(1000.0)
    history: list[Detections] = []
    d = Dialogue(RecordingServices(), lambda: history[-1] if history else None, DialogueConfig(answer_window=1.0),
                 clock=clock, recent=lambda: history)
    history += [dets(998.0, (CENTRE, "cup", 0.9))] * 5  # older than a second before the latest: not counted
    history += [dets(999.2, (CENTRE, "mug", 0.6)), dets(999.5, (CENTRE, "mug", 0.5)), dets(999.8, (CENTRE, "cup", 0.9))]
    assert d.handle("what is this") == Reply(True, "It is the mug")  # the latest frame alone would say cup
    one = Dialogue(RecordingServices(), lambda: history[-1], DialogueConfig(answer_window=0.0), clock=clock,
                   recent=lambda: history)
    assert one.handle("what is this") == Reply(True, "It is the cup")
    history += [dets(1000.0, (FAR, "mug", 0.9))] * 2
    assert d.handle("what is this") == Reply(True, "It is the mug")  # mug 2, nothing 2, cup 1: the label wins a tie
    history.append(dets(1000.1, (FAR, "mug", 0.9)))
    assert d.handle("what is this") == Reply(True, "I don't know")  # nothing 3, mug 2
