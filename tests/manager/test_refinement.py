"""The Weakly-supervised train state in full, with fake modules: "explore the table" starts detector, selector,
tracker and explorer (and undoes them when one fails); the tracker's pause makes the robot ask for help; the
trajectory's end, "stop refinement", the explorer's failure and a peer dying all stop the exploration, ask
the detector for the update and wait for it; the robot then says what was added, and returns to inference."""
from __future__ import annotations

import pytest

from r1det.manager.dialogue import REFINEMENT_PEERS, WATCHED, Dialogue, DialogueConfig, Reply
from tests.helpers import Clock
from tests.manager.fakes import RecordingServices

START = [("detector", "start refinement"), ("selector", "refine"), ("tracker", "propagate"), ("explorer", "start"),
         ("gaze", "stop")]
STOP = [("explorer", "stop"), ("selector", "stop"), ("tracker", "stop"), ("detector", "stop refinement")]
UPDATING = "ok updating the model with 12 annotated frames"
REFINING = {"state": "refine", "refine": {"offered": 40, "annotated": 12, "annotations_total": 12, "refused": 0,
                                          "by": {"self": 3, "tracker": 7, "teacher": 2}},
            "last_error": "", "last_refinement": None}
DONE = {"state": "inference", "last_error": "",
        "last_refinement": {"images": 12, "by": {"self": 3, "tracker": 7, "teacher": 1, "human:alice": 1},
                            "refused": 0, "seconds": 4.2}}
NOT_SURE = "I am not sure about what I see, can you help me?"
ROUND = len(REFINEMENT_PEERS + WATCHED)  # polls until every peer was asked once


class Rig:
    def __init__(self, **cfg) -> None:
        self.services = RecordingServices()
        self.clock = Clock()
        self.d = Dialogue(self.services, config=DialogueConfig(**{"poll_period": 0.5, **cfg}), clock=self.clock)

    def explore(self) -> None:
        self.services.detector_status = dict(REFINING)
        assert self.d.handle("explore the table") == Reply(True, "Ok, I am going to explore the table")
        assert self.d.state == "weakly_supervised_train"
        assert self.services.commands() == START
        self.services.calls.clear()

    def tick(self, n: int = 1) -> None:
        for _ in range(n):
            self.clock.t += 0.6
            self.d.poll()


@pytest.fixture
def rig():
    return Rig()


def test_the_full_story_trajectory_end_with_a_human_asked(rig):
    d, s = rig.d, rig.services
    rig.explore()
    d.on_refine(["step", 1, 4, "look left"])
    rig.tick(3)  # polls the detector and, round robin, explorer, selector and tracker
    assert [c for c in s.calls if c[0] != "detector"] == [("explorer", "status"), ("selector", "status"),
                                                         ("tracker", "status")]
    assert d.state == "weakly_supervised_train" and d.status()["exploration"] == {"step": 1, "steps": 4,
                                                                                  "name": "look left"}
    d.take_spoken()
    d.on_refine(["pause", "no_tracks"])
    d.on_refine(["pause", "track_failed"])  # still one pause: asked once
    assert d.take_spoken() == [NOT_SURE] and d.status()["paused"] == "no_tracks"
    d.on_refine(["resume"])
    assert d.take_spoken() == [] and d.status()["paused"] is None
    d.on_refine(["pause", "overlap"])  # a new pause: asked again
    d.on_refine(["resume"])
    assert d.take_spoken() == [NOT_SURE]
    # the web annotator's request timed out: the robot says so, then the tracker resumes
    d.on_refine(["pause", "no_tracks"])
    d.on_refine(["unanswered", "ws-9", "nobody annotated the image in 120 seconds"])
    d.on_refine(["resume"])
    assert d.take_spoken() == [NOT_SURE, "Never mind, nobody annotated the image in 120 seconds; I go on exploring"]

    s.replies[("detector", "stop refinement")] = UPDATING
    s.calls.clear()
    d.on_refine(["finished", 4])
    assert s.commands() == STOP and d.state == "refinement_update"
    assert d.take_spoken() == ["I have finished exploring the table; I keep the 12 annotated images gathered so "
                               "far and update my model with them"]
    rig.tick(2)  # the race: still refining for a moment after the stop reply
    assert d.state == "refinement_update"
    s.detector_status = {**REFINING, "state": "inference"}  # inference, but not the update's record yet
    rig.tick()
    assert d.state == "refinement_update"
    s.detector_status = DONE
    rig.tick()
    assert d.state == "inference"
    assert d.take_spoken() == ["I updated my model with 12 new images (2 from you)"]
    assert s.sent("gaze") == ["home"]
    assert d.status()["refine_events"] == {"taken": 10, "ignored": 0, "bad": 0}
    d.on_refine(["resume"])  # a late event: ignored, nothing said
    assert d.take_spoken() == [] and d.status()["refine_events"]["ignored"] == 1


def test_stop_refinement_asks_for_the_update_and_waits_for_it(rig):
    d, s = rig.d, rig.services
    rig.explore()
    s.replies[("detector", "stop refinement")] = UPDATING
    assert d.handle("stop refinement") == Reply(
        True, "Ok, I stop exploring; I keep the 12 annotated images gathered so far and update my model with them")
    assert s.commands() == STOP and d.state == "refinement_update"
    assert d.handle("what is this") == Reply(False, "I am updating my model now; wait until it is done")
    assert d.handle("stop refinement") == Reply(False, "I already stopped exploring; I am updating my model")
    s.detector_status = {**DONE, "last_refinement": {**DONE["last_refinement"], "by": {"self": 12}}}
    rig.tick()
    assert d.state == "inference" and d.last_reply == Reply(True, "I updated my model with 12 new images (0 from you)")


def test_a_round_counter_tells_a_new_update_from_the_previous_one(rig):
    d, s = rig.d, rig.services
    old = {**DONE["last_refinement"], "round": 1}
    s.detector_status = {**REFINING, "last_refinement": old}
    assert d.handle("explore").ok
    s.replies[("detector", "stop refinement")] = UPDATING
    d.handle("stop refinement")
    s.detector_status = {**DONE, "last_refinement": old}  # inference with the previous round's record
    rig.tick(2)
    assert d.state == "refinement_update"
    s.detector_status = {**DONE, "last_refinement": {**old, "round": 2, "images": 5, "by": {"teacher": 5}}}
    rig.tick()
    assert d.state == "inference" and d.last_reply.text == "I updated my model with 5 new images (5 from you)"


def test_nothing_gathered_leaves_the_model_unchanged(rig):
    d, s = rig.d, rig.services
    rig.explore()
    s.replies[("detector", "stop refinement")] = "ok refinement stopped: no annotated frames, the model is unchanged"
    assert d.handle("stop refinement") == Reply(True, "Ok, I stop exploring")
    s.detector_status = {"state": "inference", "last_error": ""}
    rig.tick()
    assert d.state == "inference" and d.last_reply == Reply(True, "I gathered no new images, so my model is unchanged")


def test_a_failed_update_is_said(rig):
    d, s = rig.d, rig.services
    rig.explore()
    s.replies[("detector", "stop refinement")] = UPDATING
    d.handle("stop refinement")
    s.detector_status = {**REFINING, "state": "inference", "last_error": "refine failed: out of memory"}
    rig.tick()
    assert d.state == "inference"
    assert d.last_reply == Reply(False, "Sorry, I could not update my model: refine failed: out of memory")


def test_an_update_that_never_ends_times_out(rig):
    r = Rig(update_timeout=10.0)
    r.explore()
    r.services.replies[("detector", "stop refinement")] = UPDATING
    r.d.handle("stop refinement")
    r.tick(5)
    assert r.d.state == "refinement_update"
    r.clock.t += 10
    r.d.poll()
    assert r.d.state == "inference"
    assert r.d.last_reply == Reply(False, "Sorry, the detector did not confirm the update of my model within 10 s")


@pytest.mark.parametrize("failing,undone", [
    ("detector", []),
    ("selector", [("detector", "stop refinement")]),
    ("tracker", [("selector", "stop"), ("detector", "stop refinement")]),
    ("explorer", [("tracker", "stop"), ("selector", "stop"), ("detector", "stop refinement")]),
])
def test_a_start_failure_undoes_what_was_started(rig, failing, undone):
    d, s = rig.d, rig.services
    s.absent.add(failing)
    r = d.handle("explore the table")
    assert r == Reply(False, f"Sorry, the {failing} is not running (no RPC port for the {failing})")
    assert d.state == "inference"
    started = [c for c in START[:4] if c[0] != failing][: [p for p, _ in START].index(failing)]
    assert s.commands() == started + [START[[p for p, _ in START].index(failing)]] + undone


def test_a_refusal_to_start_is_said_and_undone(rig):
    rig.services.refuse["propagate"] = "no image yet"
    r = rig.d.handle("explore")
    assert r == Reply(False, "Sorry, the tracker refused 'propagate': no image yet") and rig.d.state == "inference"
    assert rig.services.commands()[-2:] == [("selector", "stop"), ("detector", "stop refinement")]


def test_the_explorer_failing_ends_the_exploration_keeping_what_was_gathered(rig):
    d, s = rig.d, rig.services
    rig.explore()
    s.replies[("detector", "stop refinement")] = "ok updating the model with 7 annotated frames"
    d.on_refine(["failed", "step 3 (look right) timed out after 20 s"])
    assert s.commands() == STOP and d.state == "refinement_update"
    assert d.last_reply.text == ("I could not go on exploring the table (step 3 (look right) timed out after 20 s); "
                                 "I keep the 7 annotated images gathered so far and update my model with them")
    s.detector_status = {**DONE, "last_refinement": {"images": 7, "by": {"self": 7}}}
    rig.tick()
    assert d.state == "inference" and d.last_reply.text == "I updated my model with 7 new images (0 from you)"


@pytest.mark.parametrize("peer", ["explorer", "selector", "tracker"])
def test_a_peer_dying_mid_refinement_is_said_and_the_update_is_requested(peer):
    r = Rig(max_poll_failures=3)
    d, s = r.d, r.services
    r.explore()
    r.tick(ROUND)  # all answer
    s.absent.add(peer)
    s.replies[("detector", "stop refinement")] = "ok updating the model with 12 annotated frames"
    r.tick(2 * ROUND)  # two rounds: two failures of the dead one in a row
    assert d.state == "weakly_supervised_train"
    r.tick(ROUND)
    assert d.state == "refinement_update"
    assert d.last_reply.text == (f"I lost contact with the {peer}, so I stopped exploring; I keep the 12 annotated "
                                 "images gathered so far and update my model with them")
    assert ("detector", "stop refinement") in s.commands()
    s.detector_status = DONE
    r.tick()
    assert d.state == "inference" and d.last_reply.text == "I updated my model with 12 new images (2 from you)"


def test_a_peer_answering_nonsense_counts_as_a_failure():
    r = Rig(max_poll_failures=1)
    r.explore()
    r.services.replies[("selector", "status")] = "ok not json"
    r.tick(2)
    assert r.d.state == "refinement_update" and r.d.last_reply.text.startswith("I lost contact with the selector")


def test_the_detector_lost_while_exploring_or_updating(rig):
    r = Rig(max_poll_failures=2)
    r.explore()
    r.services.absent.add("detector")
    r.tick(2)
    assert r.d.state == "inference" and r.d.last_reply == Reply(False, "I lost contact with the detector, so I stopped")
    assert [c for c in r.services.commands() if c[0] != "gaze"] == [("explorer", "stop"), ("selector", "stop"),
                                                                    ("tracker", "stop")]
    r.services.absent.clear()
    r.services.calls.clear()
    r.explore()
    r.services.replies[("detector", "stop refinement")] = UPDATING
    r.d.handle("stop refinement")
    r.services.absent.add("detector")
    r.tick(2)
    assert r.d.state == "inference" and r.d.last_reply.text == "I lost contact with the detector, so I stopped"


def test_a_detector_that_stopped_refining_by_itself_ends_the_exploration(rig):
    d, s = rig.d, rig.services
    rig.explore()
    s.detector_status = {"state": "inference", "last_error": ""}  # e.g. restarted: it forgot the refinement
    s.refuse["stop refinement"] = "I am not refining now"
    rig.tick(2)  # not at once: one reply may be stale
    assert d.state == "weakly_supervised_train"
    rig.tick()
    assert d.state == "refinement_update"
    assert d.last_reply.text == "I could not go on exploring the table (the detector is not refining any more)"
    rig.tick()
    assert d.state == "inference" and d.last_reply == Reply(
        False, "Sorry, I could not update my model: the detector refused 'stop refinement': I am not refining now")


def test_an_older_detector_without_update_records(rig):
    d, s = rig.d, rig.services
    s.detector_status = {"state": "refine"}
    assert d.handle("explore").ok
    s.replies[("detector", "stop refinement")] = "ok updating the model with 9 annotated frames"
    d.handle("stop refinement")
    s.detector_status = {"state": "inference"}
    rig.tick()
    assert d.state == "inference" and d.last_reply.text == "I updated my model with 9 new images"


@pytest.mark.parametrize("values", [[], [3], ["dance"], ["step", 5, 4, "x"], ["step", "1", 4, "x"], ["finished"],
                                    ["resume", "now"], ["pause"], ["step", True, 4, "x"], ["finished", -1]])
def test_bad_refine_events_are_dropped_and_counted(rig, values):
    rig.explore()
    rig.d.on_refine(values)
    assert rig.d.state == "weakly_supervised_train" and rig.d.status()["refine_events"]["bad"] == 1
    assert rig.d.take_spoken() == ["Ok, I am going to explore the table"]


def test_refine_events_outside_the_exploration_are_ignored(rig):
    rig.d.on_refine(["pause", "no_tracks"])
    rig.d.on_refine(["finished", 3])
    assert rig.d.state == "inference" and rig.d.take_spoken() == []
    assert rig.d.status()["refine_events"] == {"taken": 0, "ignored": 2, "bad": 0}


@pytest.mark.parametrize("peer", ["tracker", "sim", "detector"])
def test_a_peer_restarted_mid_refinement_is_said_and_the_exploration_stops(peer):
    """A module killed and restarted by the launcher answers again, but its state is gone: its runtime's
    ``started`` changed, and the manager stops the exploration safely and says why."""
    r = Rig()
    d, s = r.d, r.services
    for p in REFINEMENT_PEERS + WATCHED:
        s.statuses[p] = {"started": 100.0}  # started before the exploration
    r.explore()
    s.detector_status = {**REFINING, "started": 100.0}
    r.tick(ROUND)
    assert d.state == "weakly_supervised_train"
    s.replies[("detector", "stop refinement")] = "ok updating the model with 4 annotated frames"
    if peer == "detector":
        s.detector_status = {**s.detector_status, "started": r.clock.t}
    else:
        s.statuses[peer] = {"started": r.clock.t}
    r.tick(ROUND)
    assert d.state == "refinement_update"
    assert d.last_reply.text == (f"The {peer} restarted, so I stopped exploring; I keep the 4 annotated images "
                                 "gathered so far and update my model with them")


def test_a_restart_while_idle_is_no_restart_of_the_next_teaching():
    r = Rig()
    d, s = r.d, r.services
    s.statuses["sim"] = {"started": 100.0}
    s.detector_status = {"state": "train", "started": 100.0}
    assert d.handle("have a look at this mug").ok
    r.tick(len(WATCHED))
    s.detector_status = {"state": "inference", "last_trained": "mug", "classes": ["mug"], "started": 100.0}
    r.tick()
    assert d.state == "inference"
    s.statuses["sim"] = {"started": r.clock.t}  # restarted while nothing was going on
    s.detector_status = {"state": "train", "started": 100.0}
    assert d.handle("have a look at this cup").ok
    r.tick(2 * len(WATCHED))
    assert d.state == "supervised_train"


@pytest.mark.parametrize("peer", ["sim", "blobber", "gaze", "detector"])
def test_a_module_restarted_under_a_teaching_stops_it_and_the_robot_says_why(peer):
    r = Rig()
    d, s = r.d, r.services
    for p in WATCHED:
        s.statuses[p] = {"started": 100.0}
    s.detector_status = {"state": "train", "started": 100.0}
    assert d.handle("have a look at this mug").ok and d.state == "supervised_train"
    s.calls.clear()
    # killed before any poll of the teaching, back at once: still seen as restarted
    if peer == "detector":  # back, with the model it had: not learning
        s.detector_status = {"state": "inference", "last_trained": "", "started": r.clock.t + 0.1}
    else:
        s.statuses[peer] = {"started": r.clock.t + 0.1}
    r.tick(len(WATCHED) + 1)
    assert d.state == "inference" and d.training is None
    assert d.last_reply.text == f"The {peer} restarted, so I stopped learning the mug"
    assert ("detector", "cancel") in s.commands() and ("gaze", "home") in s.commands()


def test_a_restarted_manager_ends_the_exploration_its_predecessor_left_running():
    """Killed mid-exploration and restarted, the manager finds the detector refining since before it started:
    it stops the explorer, the selector and the tracker, asks for the update and says why, once."""
    r = Rig()
    d, s = r.d, r.services
    s.absent.add("detector")  # not up yet: asked again at the next poll
    r.tick()
    assert d.state == "inference" and not s.commands()
    s.absent.clear()
    s.detector_status = {**REFINING, "state_since": r.clock.t - 60}  # refining for the manager that died
    s.replies[("detector", "stop refinement")] = UPDATING
    r.tick()
    assert d.state == "refinement_update" and s.commands() == STOP
    assert d.last_reply.text == ("I restarted while exploring the table, so I stopped exploring; I keep the 12 "
                                 "annotated images gathered so far and update my model with them")
    s.detector_status = DONE
    r.tick()
    assert d.state == "inference" and d.last_reply.text.startswith("I updated my model with 12 new images")
    s.calls.clear()
    r.tick(3)
    assert s.calls == []  # checked once: no more polls while idle


@pytest.mark.parametrize("detector", [
    {"state": "inference", "state_since": 900.0},        # nothing was left running
    {"state": "refine", "state_since": 1000.5},          # refining since after this manager started: not orphaned
    {"state": "refine"},                                 # a detector that does not say since when: left alone
])
def test_the_start_up_check_leaves_alone_what_is_not_a_predecessors_work(detector):
    r = Rig()
    r.services.detector_status = {**REFINING, **detector} if detector["state"] == "refine" else detector
    r.tick(3)
    assert r.d.state == "inference" and r.services.commands() == [] and r.d.last_reply is None


def test_a_restarted_manager_cancels_the_teaching_its_predecessor_left_running():
    r = Rig()
    s = r.services
    s.detector_status = {"state": "train", "state_since": r.clock.t - 5,
                         "collecting": {"label": "mug_3", "have": 40, "need": 150}}
    r.tick()
    assert r.d.state == "inference" and s.commands() == [("detector", "cancel"), ("gaze", "home")]
    assert r.d.last_reply.text == "I restarted while learning the mug 3, so I stopped; show it to me again"


def test_the_start_up_check_gives_up_after_startup_check_seconds_and_a_command_ends_it():
    r = Rig(startup_check=2.0)
    r.services.absent.add("detector")
    r.tick(5)  # 3 s: given up
    r.services.absent.clear()
    r.services.detector_status = {**REFINING, "state_since": 0.0}
    r.tick(2)
    assert r.d.state == "inference" and r.services.commands() == []
    r2 = Rig()
    r2.services.detector_status = {"state": "train", "state_since": 0.0}  # taught by this manager, at once
    assert r2.d.handle("have a look at this mug").ok
    r2.tick()
    assert r2.d.state == "supervised_train" and ("detector", "cancel") not in r2.services.commands()
