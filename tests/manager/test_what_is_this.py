"""'what is this' answered from the detections of the last second: a vote per frame, not one frame; per frame
the detection on the closest blob (the object the person shows), or with no blob the one at the centre."""
from __future__ import annotations

import numpy as np
import pytest

from r1det.bus import Detections
from r1det.manager.dialogue import Dialogue, DialogueConfig, Reply
from r1det.manager.scene import blob_detection, name_at_centre, name_shown, on_blob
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


# ---------------------------------------------------------------- the object shown: the detection on the blob
UPPER = [130, 10, 190, 70]      # the object held up: its detection in the upper part of the image
HELD = [125, 5, 195, 85]        # the closest blob: the object (and a little of the hand)
ARM = [120, 5, 200, 200]        # a blob spanning the object and the arm holding it


def test_the_reported_case_the_object_held_up_is_named():
    """'have a look at this mug 1', then 'what is this': mug_1 at 0.5-0.6 in the upper part of the image was
    not named by the centre rule; on the blob it is, also with a more confident object at the centre."""
    frames = [frame((UPPER, "mug_1", s)) for s in (0.5, 0.6, 0.55)]
    assert name_at_centre(frames, W, H) is None  # centre (160, 40): 80 px from the centre, more than 64
    assert name_shown(frames, [np.array(HELD)] * 3, W, H) == "mug_1"
    assert name_shown(frames, [np.array(ARM)] * 3, W, H) == "mug_1"  # inside a larger blob
    busy = [frame((UPPER, "mug_1", 0.5), (CENTRE, "book_4", 0.9))] * 3
    assert name_at_centre(busy, W, H) == "book_4"
    assert name_shown(busy, [np.array(HELD)] * 3, W, H) == "mug_1"  # the book is not on the blob


def test_blob_detection_takes_the_most_confident_box_on_the_blob():
    boxes = np.array([UPPER, [135, 15, 185, 65], CENTRE, [0, 0, 320, 240]], np.float32)
    assert blob_detection(boxes, [0.5, 0.7, 0.9, 0.95], ["mug", "cup", "book", "room"], np.array(HELD)) == 1
    # the whole-image box contains the blob, but only 7 % of it is on the blob
    assert on_blob(boxes, np.array(HELD)).round(2).tolist() == [1.0, 1.0, 0.0, 0.07]
    big = np.array([[120, 0, 200, 90]], np.float32)  # a box somewhat larger than the blob: 78 % on it
    assert blob_detection(big, [0.9], ["mug"], np.array(HELD)) == 0
    half = np.array([[160, 10, 220, 70]], np.float32)  # 35 of its 60 px columns on the blob: 0.58
    assert blob_detection(half, [0.9], ["mug"], np.array(HELD)) == 0
    assert blob_detection(half, [0.9], ["mug"], np.array(HELD), min_overlap=0.6) is None


def test_blob_rule_empty_inputs_and_fallback():
    assert blob_detection(np.zeros((0, 4)), [], [], np.array(HELD)) is None
    assert blob_detection(np.array([UPPER], np.float32), [0.5], ["mug"], np.array([0, 0, 0, 0])) is None
    assert name_shown([], [], W, H) is None
    frames = [frame((CENTRE, "mug", 0.5)), frame((UPPER, "cup", 0.6))]
    assert name_shown(frames, [None, None], W, H) == name_at_centre(frames, W, H) == "mug"  # no blob: the centre
    assert name_shown(frames, [None, np.array(HELD)], W, H) == "cup"  # mug 1, cup 1: cup's score wins the tie
    with pytest.raises(ValueError, match="one blob"):
        name_shown(frames, [None], W, H)
    with pytest.raises(ValueError, match="min_overlap"):
        blob_detection(np.zeros((0, 4)), [], [], np.array(HELD), min_overlap=2)


def blob(stamp: float, box, size=(0, 0)) -> Detections:
    return Detections(stamp=stamp, image_seq=1, boxes=np.asarray([box], np.float32), scores=[1.0], labels=["blob"],
                      classes=["blob"], width=size[0], height=size[1])


def test_dialogue_names_the_object_on_the_blob_nearest_in_time():
    clock = Clock(1000.0)
    history = [dets(999.4 + 0.2 * k, (UPPER, "mug_1", 0.55), (CENTRE, "book_4", 0.9)) for k in range(4)]
    blobs: list[Detections] = []
    d = Dialogue(RecordingServices(), lambda: history[-1], DialogueConfig(answer_window=1.0), clock=clock,
                 recent=lambda: history, blobs=lambda: blobs)
    assert d.handle("what is this") == Reply(True, "It is the book 4")  # no blob: the centre rule
    blobs.append(blob(990.0, HELD))
    assert d.handle("what is this") == Reply(True, "It is the book 4")  # a blob older than max_age: the same
    blobs += [blob(999.45, HELD), blob(999.85, HELD)]
    assert d.handle("what is this") == Reply(True, "It is the mug 1")
    blobs[:] = [blob(1000.0, [280, 200, 360, 280], size=(640, 480))]  # 640x480 blobs, scaled to the 320x240 frames
    assert d.handle("what is this") == Reply(True, "It is the book 4")  # (140, 100, 180, 140): on the book
    blobs[:] = [blob(1000.0, [250, 10, 310, 70])]  # a blob on nothing detected
    assert d.handle("what is this") == Reply(True, "I don't know")


def test_dialogue_frames_far_in_time_from_any_blob_use_the_centre():
    clock = Clock(1000.0)
    history = [dets(998.5, (CENTRE, "book_4", 0.9)), dets(999.0, (CENTRE, "book_4", 0.9)),
               dets(999.5, (UPPER, "mug_1", 0.5))]

    def ask(gap: float) -> Reply:
        d = Dialogue(RecordingServices(), lambda: history[-1], DialogueConfig(answer_window=1.0, blob_gap=gap),
                     clock=clock, recent=lambda: history, blobs=lambda: [blob(999.5, HELD)])
        return d.handle("what is this")

    assert ask(0.2) == Reply(True, "It is the book 4")  # only the last frame has a blob: book 2 (centre), mug 1
    assert ask(1.0) == Reply(True, "I don't know")  # every frame has it: nothing on it twice, mug once
