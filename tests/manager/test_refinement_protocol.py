"""The refinement protocol as the manager reads it: refine:i events, the stop reply, when the update is over."""
from __future__ import annotations

import pytest

from r1det.manager.refinement import (
    Outcome,
    RefineEvent,
    UpdateWait,
    human_images,
    newer,
    parse_refine_event,
    stop_reply_frames,
    update_outcome,
)


def test_events():
    assert parse_refine_event(["pause", "no_tracks"]) == RefineEvent("pause", "no_tracks")
    assert parse_refine_event(["resume"]) == RefineEvent("resume")
    assert parse_refine_event(["step", 2, 5, "look left"]) == RefineEvent("step", step=2, steps=5, name="look left")
    assert parse_refine_event(["finished", 5]) == RefineEvent("finished", steps=5)
    assert parse_refine_event(["failed", "step", 3, "timed out"]) == RefineEvent("failed", "step 3 timed out")
    assert (parse_refine_event(["unanswered", "ws-7", "nobody annotated the image in 120 seconds"])
            == RefineEvent("unanswered", "nobody annotated the image in 120 seconds", name="ws-7"))
    for bad in ([], [1], ["pause"], ["resume", 1], ["step", 0, 5, "x"], ["step", 1, 5], ["finished", "5"],
                ["finished", 1.5], ["stop"], ["unanswered", "ws-7"]):
        with pytest.raises(ValueError):
            parse_refine_event(bad)


def test_stop_reply_and_human_images():
    assert stop_reply_frames("updating the model with 12 annotated frames") == 12
    assert stop_reply_frames("refinement stopped: no annotated frames, the model is unchanged") == 0
    assert stop_reply_frames("stopped") is None
    assert human_images({"self": 3, "tracker": 4, "teacher": 1, "human:alice": 2}) == 3
    assert human_images({}) == 0
    assert human_images({"teacher": -1}) is None and human_images([1]) is None


def test_newer_and_outcome():
    assert newer({"images": 1}, None) and not newer(None, None)
    assert newer({"images": 1, "round": 2}, {"images": 1, "round": 1})
    assert not newer({"images": 9, "round": 1}, {"images": 1, "round": 1})  # the counter decides
    assert not newer({"images": 1}, {"images": 1}) and newer({"images": 2}, {"images": 1})
    wait = UpdateWait(True, 4, before={"images": 1}, error_before="")
    assert update_outcome(wait, {"state": "refine"}) is None
    assert update_outcome(wait, {"state": "inference", "last_refinement": {"images": 1}}) is None  # the old record
    assert update_outcome(wait, {"state": "inference", "last_refinement": {"images": 4, "by": {"teacher": 4}}}) == \
        Outcome("updated", 4, 4)
    assert update_outcome(wait, {"state": "inference", "last_error": "refine failed: x",
                                 "last_refinement": {"images": 1}}) == Outcome("failed", why="refine failed: x")
    assert update_outcome(wait, {"state": "inference"}) == Outcome("updated", 4)  # an older detector
    assert update_outcome(UpdateWait(False), {"state": "inference"}) == Outcome("unchanged")
    assert update_outcome(UpdateWait(False, why="no"), {"state": "inference"}) == Outcome("failed", why="no")
