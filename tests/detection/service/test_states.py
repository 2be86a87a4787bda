"""The detector's states as data (fsm/detector.toml): every state x command, allowed or refused with its
reply; the states the status reports; the file's checks."""
from __future__ import annotations

import re

import pytest

from r1det.detection.service.states import COMMANDS, EVENTS, DetectorSpec, DetectorStates
from r1det.manager import dialogue
from tests.helpers import Clock

TRAIN = "busy: learning mug; wait until the state is inference"
UPDATE = "busy: refine in progress; wait until the state is inference"
RETRAIN = "busy: retrain in progress; wait until the state is inference"
NOT_LEARNING = "I am not learning now"
A = None  # allowed

#: state -> the reply (after "fail ") to each command of COMMANDS, or A; "start_refinement" with a class known.
TABLE = {
    #                train    forget   forget_all start_r. stop_r.  save     load_m.  load_d.  list  cancel
    "inference":     (A,      A,       A,        A,       "I am not refining now", A, A, A,   A,    NOT_LEARNING),
    "train":         (TRAIN,  TRAIN,   TRAIN,    TRAIN,   TRAIN,   TRAIN,   TRAIN,   TRAIN,   A,    A),
    "refine":        ("refining: stop refinement first", A, A, A, A, A,     A,       A,       A,    NOT_LEARNING),
    "refine_update": (UPDATE, UPDATE,  UPDATE,   UPDATE,  UPDATE,  UPDATE,  UPDATE,  UPDATE,  A,    UPDATE),
    "retrain":       (RETRAIN, RETRAIN, RETRAIN, RETRAIN, RETRAIN, RETRAIN, RETRAIN, RETRAIN, A,    RETRAIN),
}
#: How each state is reached from ``inference``: events fired in order.
PATH = {
    "inference": [],
    "train": ["train"],
    "refine": ["start_refinement"],
    "refine_update": ["start_refinement", "stop_refinement"],
    "retrain": ["load_dataset"],
}
FACTS = {"classes": 1, "annotations": 1}


def in_state(state: str) -> DetectorStates:
    s = DetectorStates()
    for event in PATH[state]:
        assert s.fire(event, "mug", **FACTS) is None, (state, event)
    assert s.state == state
    return s


def test_the_table_covers_every_state_and_command():
    assert set(TABLE) == set(DetectorStates().spec.machine.states)
    assert all(len(row) == len(COMMANDS) for row in TABLE.values())


@pytest.mark.parametrize("state", list(TABLE))
@pytest.mark.parametrize("command", COMMANDS)
def test_every_state_and_command(state, command):
    s = in_state(state)
    expected = TABLE[state][COMMANDS.index(command)]
    assert s.refusal(command, "mug", **FACTS) == expected
    assert s.state == state  # asking does not move the machine
    assert s.fire(command, "mug", **FACTS) == expected
    if expected is not None:
        assert s.state == state  # a refused command changes nothing


def test_where_each_command_and_event_leads():
    dest = {}
    for state in TABLE:
        for event in COMMANDS + EVENTS:
            s = in_state(state)
            if s.fire(event, "mug", **FACTS) is None:
                dest[state, event] = s.state
    assert dest[("inference", "train")] == "train" and dest[("inference", "start_refinement")] == "refine"
    assert dest[("inference", "load_dataset")] == "retrain" and dest[("refine", "load_dataset")] == "retrain"
    assert dest[("refine", "stop_refinement")] == "refine_update" and dest[("refine", "start_refinement")] == "refine"
    assert dest[("train", "collected")] == "train" and dest[("train", "timed_out")] == "inference"
    assert dest[("inference", "recover")] == "refine_update"  # a journal found at start-up
    assert {s for (s, e) in dest if e == "recover"} == {"inference"}
    assert {s for (s, e) in dest if e == "finished"} == {"train", "refine_update", "retrain"}
    assert all(dest[s, "finished"] == "inference" for s in ("train", "refine_update", "retrain"))
    changes = {(s, e): d for (s, e), d in dest.items() if d != s}
    assert set(changes) == {("inference", "train"), ("inference", "start_refinement"), ("inference", "load_dataset"),
                            ("inference", "recover"), ("train", "cancel"),
                            ("refine", "load_dataset"), ("refine", "stop_refinement"), ("train", "timed_out"),
                            ("train", "finished"), ("refine_update", "finished"), ("retrain", "finished")}


def test_guards():
    s = DetectorStates()
    assert s.fire("start_refinement", classes=0) == "no class to refine: train one first" and s.state == "inference"
    s = in_state("refine")
    assert s.fire("stop_refinement", annotations=0) is None and s.state == "inference"  # nothing to add


def test_reported_states_follow_the_manager_contract():
    """The manager ends its training states only on "inference"; "train" means the training it asked for."""
    report = {name: DetectorStates().spec.report[name] for name in TABLE}
    assert report == {"inference": "inference", "train": "train", "refine": "refine", "refine_update": "refine",
                      "retrain": "retrain"}
    contract = re.search(r"``state`` one of (.*?), and", dialogue.__doc__ or "", re.S)
    assert contract is not None
    assert set(report.values()) == set(re.findall(r'``"(\w+)"``', contract.group(1)))
    s = in_state("retrain")
    assert (s.report, s.scores, s.offers) == ("retrain", False, False)
    assert [in_state(n).offers for n in TABLE] == [False, False, True, False, False]
    assert [in_state(n).scores for n in TABLE] == [True, False, True, True, False]


def test_file_checks():
    good = DetectorSpec.load()
    raw = {"initial": "inference",
           "states": {n: {"report": good.report[n], "scores": n in good.scores, "offers": n in good.offers}
                      for n in good.machine.states},
           "transitions": [{"trigger": t["trigger"], "source": t["source"],
                            **({"dest": t["dest"]} if t["dest"] else {"internal": True}),
                            **({"conditions": t["conditions"]} if "conditions" in t else {})}
                           for t in good.machine.transitions],
           "unmet": dict(good.unmet)}
    assert DetectorSpec.from_dict(raw).report == good.report
    bad = {**raw, "states": {**raw["states"], "train": {**raw["states"]["train"], "report": "supervised"}}}
    with pytest.raises(ValueError, match="report must be one of"):
        DetectorSpec.from_dict(bad)
    bad = {**raw, "states": {**raw["states"], "train": {"report": "train", "scores": False}}}
    with pytest.raises(ValueError, match="offers = true or false"):
        DetectorSpec.from_dict(bad)
    with pytest.raises(ValueError, match="missing \\['list'\\]"):
        DetectorSpec.from_dict({**raw, "transitions": [t for t in raw["transitions"] if t["trigger"] != "list"]})
    with pytest.raises(ValueError, match="guards"):
        DetectorSpec.from_dict({**raw, "transitions": raw["transitions"] + [
            {"trigger": "list", "source": "train", "internal": True, "conditions": ["is_sunny"]}]})


def test_state_since_moves_when_the_reported_state_changes_only():
    """``state_since`` (status) lets a restarted manager tell its predecessor's work from its own."""
    clock = Clock(50.0)
    s = DetectorStates(clock=clock)
    assert s.since == 50.0
    clock.t = 60.0
    s.fire("start_refinement", "mug", **FACTS)
    assert s.report == "refine" and s.since == 60.0
    clock.t = 70.0
    s.fire("start_refinement", "mug", **FACTS)  # refine -> refine: the same round goes on
    assert s.since == 60.0
    assert s.fire("train", "mug", **FACTS) is not None and s.since == 60.0  # refused: nothing moves
    s.fire("stop_refinement", "mug", **FACTS)
    assert s.state == "refine_update" and s.report == "refine" and s.since == 60.0  # reported as refine still
    s.fire("finished", "mug", **FACTS)
    assert s.report == "inference" and s.since == 70.0
