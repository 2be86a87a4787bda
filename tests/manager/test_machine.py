"""The state machine as a table: each trigger from each state lands where the table says, with the
reply kind (ok / fail) the table says; and bad machine files are rejected."""
from __future__ import annotations

import numpy as np
import pytest

from r1det.bus import Detections
from r1det.manager.dialogue import Dialogue
from r1det.manager.machine import MachineSpec, build_machine
from tests.helpers import Clock
from tests.manager.fakes import RecordingServices

IN, S, W, R = "inference", "supervised_train", "weakly_supervised_train", "refinement_update"
EVENTS = ["train", "forget", "forget_all", "explore", "stop_refinement", "what_is_this", "where_is",
          "look_at", "look_around", "go_home", "goodbye", "training_finished", "refinement_finished",
          "detector_lost", "exploration_finished", "exploration_failed", "peer_lost", "tracker_paused",
          "tracker_resumed", "annotation_unanswered", "peer_restarted", "orphaned_refinement", "orphaned_teaching"]
#: annotation by voice: in every state the sentence goes to the web page and the robot says so
ANNOTATE_EVENTS = ["annotate_select", "annotate_label", "annotate_add", "annotate_delete", "annotate_done"]
REFINEMENT_EVENTS = ["exploration_finished", "exploration_failed", "peer_lost", "tracker_paused", "tracker_resumed",
                     "annotation_unanswered"]
# state -> event -> (state after, ok)
TABLE = {
    IN: {"train": (S, True), "forget": (IN, True), "forget_all": (IN, True), "explore": (W, True),
         "stop_refinement": (IN, False), "what_is_this": (IN, True), "where_is": (IN, True), "look_at": (IN, True),
         "look_around": (IN, True), "go_home": (IN, True), "goodbye": (IN, True), "training_finished": (IN, False),
         "refinement_finished": (IN, False), "detector_lost": (IN, False),
         **{e: (IN, False) for e in REFINEMENT_EVENTS}, "peer_restarted": (IN, True),
         "orphaned_refinement": (R, True), "orphaned_teaching": (IN, True)},
    S: {**{e: (S, False) for e in EVENTS}, "training_finished": (IN, True), "detector_lost": (IN, False),
        "peer_restarted": (IN, True)},
    W: {**{e: (W, False) for e in EVENTS}, "stop_refinement": (R, True), "exploration_finished": (R, True),
        "exploration_failed": (R, True), "peer_lost": (R, True), "tracker_paused": (W, True),
        "tracker_resumed": (W, True), "annotation_unanswered": (W, True), "detector_lost": (IN, False),
        "peer_restarted": (R, True)},
    # refinement_finished with no outcome given: "Sorry, I could not update my model: ..."
    R: {**{e: (R, False) for e in EVENTS}, "refinement_finished": (IN, False), "detector_lost": (IN, False),
        "peer_restarted": (R, True)},
}
for _state, _row in TABLE.items():
    _row.update({e: (_state, True) for e in ANNOTATE_EVENTS})


def make_dialogue():
    clock = Clock()
    dets = Detections(stamp=clock.t, boxes=np.array([[140, 100, 180, 140]], np.float32), scores=[0.9],
                      labels=["mug"], classes=["mug"])
    return Dialogue(RecordingServices(), lambda: dets, clock=clock)


@pytest.mark.parametrize("state", [IN, S, W, R])
@pytest.mark.parametrize("event", EVENTS + ANNOTATE_EVENTS)
def test_transition_table(state, event):
    d = make_dialogue()
    d.machine.set_state(state)
    d.training = "mug" if state == S else None
    reply = d.fire(event, label="mug", last_trained="mug")
    assert (d.state, reply.ok) == TABLE[state][event], reply.text
    assert reply.text and d.take_spoken() == [reply.text]


def test_table_covers_every_trigger_of_the_file():
    assert set(EVENTS + ANNOTATE_EVENTS) == set(MachineSpec.load().triggers)
    assert MachineSpec.load().initial == IN == make_dialogue().state


def test_refusals_say_why():
    d = make_dialogue()
    assert d.fire("stop_refinement").text == "I am not refining now"
    d.fire("train", label="red_mug")
    assert d.fire("what_is_this").text == "I am learning the red mug now; wait until I know it"
    d.machine.set_state(W)
    assert d.fire("train", label="cup").text == "I am exploring the table now; say stop refinement first"
    d.machine.set_state(R)
    assert d.fire("explore").text == "I am updating my model now; wait until it is done"


def test_machine_is_queued_and_has_only_the_files_triggers():
    d = make_dialogue()
    assert d.machine.has_queue
    assert not hasattr(d, "to_supervised_train")  # no automatic transitions


def base_spec() -> dict:
    return {"initial": "a", "states": {"a": {}, "b": {}},
            "transitions": [{"trigger": "go", "source": "a", "dest": "b"}]}


@pytest.mark.parametrize("change,match", [
    (lambda s: s.update(initial="z"), "initial state"),
    (lambda s: s.update(states={}), r"\[states"),
    (lambda s: s.update(transitions=[]), "no"),
    (lambda s: s["transitions"][0].update(dest="z"), "unknown dest"),
    (lambda s: s["transitions"][0].update(source="z"), "unknown source"),
    (lambda s: s["transitions"][0].update(internal=True), "either dest or internal"),
    (lambda s: s["transitions"][0].update(colour="red"), "unknown keys"),
    (lambda s: s["transitions"][0].update(before=3), "a name or a list"),
])
def test_bad_machine_files_are_rejected(change, match):
    spec = base_spec()
    change(spec)
    with pytest.raises(ValueError, match=match):
        MachineSpec.from_dict(spec)


def test_build_machine_checks_the_model():
    spec = MachineSpec.from_dict({**base_spec(), "transitions": [
        {"trigger": "go", "source": "*", "dest": "b", "before": "jump"}]})

    class NoJump:
        pass

    with pytest.raises(ValueError, match=r"lacks the callbacks \['jump'\]"):
        build_machine(NoJump(), spec)

    class Clash:
        def jump(self):
            pass

        def go(self):
            pass

    with pytest.raises(ValueError, match="clash"):
        build_machine(Clash(), spec)

    class Ok:
        jumped = 0

        def jump(self):
            self.jumped += 1

    m = Ok()
    build_machine(m, spec)
    m.go()
    assert m.state == "b" and m.jumped == 1
