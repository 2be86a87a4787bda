"""Modules killed with SIGKILL while the demo application teaches and explores (issue 14, "killed modules"):
the launcher restarts each and remakes its connections, the manager says what happened and returns to a safe
state, the others keep running, and nothing the detector acknowledged is lost.

- During a teaching: the refinement modules (explorer, selector, tracker, teacher), which a teaching does not
  use, are killed at once: the teaching goes on and the object is learned. Then the simulator is killed under
  the next teaching (its scene is gone when it comes back): the robot says "The sim restarted, so I stopped
  learning the ..." and the detector's collection is cancelled; then the detector: "I lost contact with the
  detector, so I stopped", and the restarted detector has the classes of its last saved model.
- During an exploration: the blobber, then the tracker are killed, each in its own exploration: the robot
  says which module restarted, stops exploring and updates its model with what was gathered. Then the
  detector, mid-round: every annotation it acknowledged (``annotations_total`` before the kill) is in its
  journal, and the restarted detector updates its model with them (``recovered``).

- The manager, mid-round: the restarted manager finds the detector refining since before it started, stops
  the exploration its predecessor began ("I restarted while exploring the table, ...") and has the model
  updated with what was gathered.

The second test kills the others, so that every module is killed once while teaching and once while exploring."""
from __future__ import annotations

import signal
import threading
import time

import pytest

from r1det.bus import Bottle
from tests.e2e.demo_app import (
    EXPLORE_BUDGET,
    FLOW_BUDGET,
    LEARN_BUDGET,
    REFINEMENT_SETTINGS,
    hang_guard,
    launch_demo,
    status,
)
from tests.helpers import wait_until

GROUP = 0
#: Seconds for a killed module to be back (the launcher's restart: a Python process, torch for the detector)
RESTART_BUDGET = 180.0


@pytest.fixture
def app(bus, tmp_path, monkeypatch):
    yield from launch_demo(bus, tmp_path, monkeypatch, **REFINEMENT_SETTINGS)


class Watcher:
    """The launcher's watch loop (``r1det run`` runs it on its main thread) on a thread of the test."""

    def __init__(self, launcher) -> None:
        self.launcher = launcher
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.3):
            self.launcher.watch_once()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(10)


@pytest.fixture
def watched(app):
    """The application with the launcher's watch loop running (it restarts what is killed)."""
    watcher = Watcher(app)
    yield app
    watcher.close()


def robot(node):
    """The simulator's, the manager's and the detector's RPC clients, a port hearing what the robot says, and
    the objects of test group ``GROUP``."""
    sim = node.rpc_client("/sim/rpc", timeout=30)
    speak = node.in_port("/t/speak:i", Bottle, strict=True, connect=["/manager/speak:o"])
    catalog = [line.split() for line in sim.call("objects").splitlines()[1:]]
    objects = [words[0] for words in catalog if words[2:] == ["test", str(GROUP)]]
    return (sim, node.rpc_client("/manager/rpc", timeout=30), node.rpc_client("/detection/rpc", timeout=30),
            speak, objects)


def kill(app, name: str) -> int:
    """SIGKILL module ``name``; returns the restart count it will have once back."""
    child = next(c for c in app.children if c.spec.name == name)
    expected = child.restarts + 1
    child.proc.send_signal(signal.SIGKILL)
    return expected


def back(app, name: str, restarts: int) -> None:
    child = next(c for c in app.children if c.spec.name == name)
    wait_until(lambda: child.restarts == restarts and child.state == "running", RESTART_BUDGET, 0.3,
               what=f"{name} restarted by the launcher")


def said(port) -> list[str]:
    out = []
    while (m := port.read(timeout=0)) is not None:
        out.append(" ".join(str(v) for v in m.values))
    return out


def hear(port, heard: list[str], text: str, budget: float) -> None:
    wait_until(lambda: (heard.extend(said(port)), any(text in s for s in heard))[1], budget, 0.2,
               what=f"the robot saying {text!r} (said: {heard})")


@hang_guard(objects=4, waits=7 * RESTART_BUDGET + 5 * EXPLORE_BUDGET + 3 * FLOW_BUDGET)
def test_killed_modules_are_restarted_and_the_robot_stops_safely(watched, node):
    app = watched
    sim, manager, detector, speak, objects = robot(node)
    first, second = objects[:2]
    wait_until(lambda: manager.call("what is this") == "ok I don't know", FLOW_BUDGET, 0.5,
               what="detections reach the manager")

    def teach(obj: str, seed: int) -> None:
        assert sim.call(f"scene handheld {obj} mixed {seed}").startswith("ok")
        time.sleep(0.5)  # the gaze finds the blob
        assert manager.call(f"have a look at this {obj.replace('_', ' ')}").startswith("ok")
        wait_until(lambda: status(detector)["collecting"] is not None, FLOW_BUDGET, 0.2, what=f"collecting {obj}")

    # the refinement modules die during a teaching that does not need them: it goes on
    teach(first, 0)
    refinement = ("exploration", "WSModule", "AnnotationsPropagator", "teacher")
    restarts = {name: kill(app, name) for name in refinement}
    wait_until(lambda: status(manager)["state"] == "inference", LEARN_BUDGET + 30, 0.2, what=f"learning {first}")
    assert status(manager)["last_reply"] == f"ok Excellent, now I know the {first.replace('_', ' ')}"
    for name, n in restarts.items():
        back(app, name, n)

    heard: list[str] = said(speak)
    # the simulator dies under a teaching: its scene is gone, so the teaching is given up
    teach(second, 1)
    back(app, "sim", kill(app, "sim"))
    hear(speak, heard, f"The sim restarted, so I stopped learning the {second.replace('_', ' ')}", 30)
    wait_until(lambda: status(detector)["state"] == "inference" and status(manager)["state"] == "inference", 30,
               0.2, what="detector and manager back in inference")
    assert status(detector)["classes"] == [first]

    # the detector dies under a teaching: the manager loses it at once; it comes back with its last model
    teach(second, 1)
    n = kill(app, "detection")
    hear(speak, heard, "I lost contact with the detector, so I stopped", 30)
    assert status(manager)["state"] == "inference"
    back(app, "detection", n)
    assert status(detector)["classes"] == [first]
    teach(second, 1)
    wait_until(lambda: status(manager)["state"] == "inference", LEARN_BUDGET + 30, 0.2, what=f"learning {second}")
    assert status(detector)["classes"] == [first, second]

    # an exploration each: a module dies mid-round, the robot says which and updates with what it gathered.
    # A refinement peer missing from max_poll_failures polls in a row is "lost" (a watched one, like the blobber,
    # may be absent): whether the tracker is back before that depends on the machine's load (its restart took
    # 11 s on a busy machine, 3 polls 3.6 s), so here the manager waits for it; each sentence is pinned by the
    # library tests (tests/manager/test_refinement.py)
    failures = manager.ask("get max_poll_failures")
    assert manager.call("set max_poll_failures 1000") == "ok max_poll_failures = 1000"
    assert sim.call(f"scene table {GROUP} A").startswith("ok")
    for name, spoken_name in (("blobber", "blobber"), ("AnnotationsPropagator", "tracker")):
        before, total = status(detector)["last_refinement"], status(detector)["refine"]["annotations_total"]
        assert manager.call("explore the table") == "ok Ok, I am going to explore the table"
        wait_until(lambda t=total: status(detector)["refine"]["annotations_total"] > t, EXPLORE_BUDGET, 0.2,
                   what="annotations of this round reaching the detector")
        back(app, name, kill(app, name))
        hear(speak, heard, f"The {spoken_name} restarted, so I stopped exploring", 60)
        wait_until(lambda: status(manager)["state"] == "inference", EXPLORE_BUDGET, 0.5, what="the update")
        last = status(detector)["last_refinement"]
        assert last != before and last["images"] > 0 and not last["error"], last
        hear(speak, heard, f"I updated my model with {last['images']} new images", 10)
    assert manager.call(f"set max_poll_failures {failures}") == f"ok max_poll_failures = {failures}"

    # the detector dies mid-round: what it acknowledged was journalled, and the restarted one applies it
    total = status(detector)["refine"]["annotations_total"]
    assert manager.call("explore the table") == "ok Ok, I am going to explore the table"
    wait_until(lambda: status(detector)["refine"]["annotations_total"] >= total + 5, EXPLORE_BUDGET, 0.1,
               what="5 annotations of this round acknowledged")
    acknowledged = status(detector)["refine"]["annotations_total"] - total  # more may come until the kill
    n = kill(app, "detection")
    hear(speak, heard, "I lost contact with the detector, so I stopped", 30)
    back(app, "detection", n)
    st = wait_until(lambda: (s := status(detector))["state"] == "inference" and s, RESTART_BUDGET, 0.5,
                    what="the recovered annotations applied")
    assert st["recovered"]["applied"] == "now" and st["recovered"]["torn"] == 0, st["recovered"]
    assert st["recovered"]["annotations"] >= 5 and st["recovered"]["annotations"] >= acknowledged, st["recovered"]
    assert st["last_refinement"]["recovered"] is True and not st["last_refinement"]["error"], st["last_refinement"]
    assert status(manager)["state"] == "inference"

    # the manager dies mid-round: nobody watches the exploration; the restarted manager finds the detector still
    # refining (whether or not the explorer reached its end meanwhile), ends the round and has the model updated
    # with what it gathered (on a loaded machine a round may gather none: then the model stays as it is)
    before = status(detector)["last_refinement"]
    assert manager.call("explore the table") == "ok Ok, I am going to explore the table"
    wait_until(lambda: status(detector)["state"] == "refine", FLOW_BUDGET, 0.2, what="the detector refining")
    back(app, "manager", kill(app, "manager"))
    st = wait_until(lambda: (s := status(manager))["state"] == "inference" and len(s["said"]) >= 2 and s,
                    EXPLORE_BUDGET, 0.5, what="the restarted manager ending the exploration and the update")
    assert st["said"][0].startswith("I restarted while exploring the table, so I stopped exploring"), st["said"]
    assert status(detector)["state"] == "inference"
    last = status(detector)["last_refinement"]
    if last != before:
        assert last["images"] > 0 and not last["error"], last
        assert st["said"][-1].startswith(f"I updated my model with {last['images']} new images"), st["said"]
    else:
        assert st["said"][-1] == "I gathered no new images, so my model is unchanged", st["said"]
    explorer = status(node.rpc_client("/exploration/rpc", timeout=30))
    assert explorer["state"] not in ("moving", "holding", "paused"), explorer  # stopped, or at its end
    assert all(c.state == "running" for c in app.children), app.status_table()



#: the modules the first test does not kill while teaching / while exploring, with the name the robot says
TEACHING_KILLS = (("blobber", "blobber"), ("gaze", "gaze"))
EXPLORING_KILLS = (("sim", "sim"), ("gaze", "gaze"), ("exploration", "explorer"), ("WSModule", "selector"))


@hang_guard(objects=2, waits=12 * RESTART_BUDGET + 6 * EXPLORE_BUDGET + 8 * FLOW_BUDGET)
def test_every_other_module_killed_while_teaching_and_while_exploring(watched, node):
    """With the first test, every module of the demo is killed once while teaching and once while exploring:
    here the blobber, the gaze and the manager under a teaching, and the simulator, the gaze, the explorer, the
    selector and the teacher under an exploration. The manager waits for a killed refinement peer
    (``max_poll_failures`` 1000, as above) and the teachings collect many frames, so that every kill is seen
    as a restart before the work it spoils could end."""
    app = watched
    sim, manager, detector, speak, objects = robot(node)
    first = objects[0]
    spoken = first.replace("_", " ")
    wait_until(lambda: manager.call("what is this") == "ok I don't know", FLOW_BUDGET, 0.5,
               what="detections reach the manager")
    heard: list[str] = []

    def teach() -> None:
        assert sim.call(f"scene handheld {first} mixed 0").startswith("ok")
        time.sleep(0.5)  # the gaze finds the blob
        said(speak)
        heard.clear()
        assert manager.call(f"have a look at this {spoken}").startswith("ok")
        wait_until(lambda: status(detector)["collecting"] is not None, FLOW_BUDGET, 0.2, what=f"collecting {first}")

    # teachings that cannot end before the kill is seen (1000 frames to collect)
    assert detector.call("set train_frames 1000") == "ok train_frames = 1000"
    for name, spoken_name in TEACHING_KILLS:
        teach()
        back(app, name, kill(app, name))
        hear(speak, heard, f"The {spoken_name} restarted, so I stopped learning the {spoken}", 60)
        wait_until(lambda: status(detector)["state"] == "inference" and status(manager)["state"] == "inference",
                   30, 0.2, what="detector and manager back in inference")
    teach()
    back(app, "manager", kill(app, "manager"))
    st = wait_until(lambda: (s := status(manager))["said"] and s, 60, 0.2, what="the restarted manager's check")
    assert st["said"] == [f"I restarted while learning the {spoken}, so I stopped; show it to me again"], st
    wait_until(lambda: status(detector)["state"] == "inference", 30, 0.2, what="the teaching cancelled")
    assert status(detector)["classes"] == []
    assert detector.call("set train_frames 60") == "ok train_frames = 60"
    teach()
    wait_until(lambda: status(manager)["state"] == "inference", LEARN_BUDGET + 30, 0.2, what=f"learning {first}")
    assert status(detector)["classes"] == [first]

    # explorations, each spoiled by one kill as soon as the detector refines; the teacher's kill spoils nothing
    # (an ask it lost is withdrawn after the tracker's human_timeout, 20 s here, and the exploration goes on)
    assert manager.call("set max_poll_failures 1000") == "ok max_poll_failures = 1000"
    tracker = node.rpc_client("/AnnotationsPropagator/rpc", timeout=30)
    assert tracker.call("set human_timeout 20") == "ok human_timeout = 20.0"
    for name, spoken_name in (*EXPLORING_KILLS, ("teacher", "")):
        assert sim.call(f"scene table {GROUP} A").startswith("ok")  # again: a restarted simulator has none
        before = status(detector)["last_refinement"]
        said(speak)
        heard.clear()
        assert manager.call("explore the table") == "ok Ok, I am going to explore the table"
        wait_until(lambda: status(detector)["state"] == "refine", FLOW_BUDGET, 0.2, what="the detector refining")
        back(app, name, kill(app, name))
        if spoken_name:
            hear(speak, heard, f"The {spoken_name} restarted, so I stopped exploring", 60)
        wait_until(lambda: status(manager)["state"] == "inference", EXPLORE_BUDGET, 0.5, what="the update")
        last = status(detector)["last_refinement"]
        ending = (f"I updated my model with {last['images']} new images" if last != before
                  else "I gathered no new images, so my model is unchanged")
        hear(speak, heard, ending, 10)
        # (the teacher's boxes name every object on the table: the update may add the ones not taught)
        assert status(detector)["state"] == "inference" and first in status(detector)["classes"]
    assert all(c.state == "running" for c in app.children), app.status_table()
    assert {c.spec.name: c.restarts for c in app.children} == {
        "sim": 1, "blobber": 1, "gaze": 2, "detection": 0, "manager": 1, "exploration": 1, "WSModule": 1,
        "AnnotationsPropagator": 0, "teacher": 1}
