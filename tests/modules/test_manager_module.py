"""The manager as a real process, with the real simulator and gaze processes on loopback.

Sentences over RPC and on ``/manager/cmd:i`` reach the gaze; what the robot says comes out on
``/manager/speak:o``; a missing detector or explorer gives a clear ``fail`` at once. The detector module
is built elsewhere: where the test needs one, its RPC port is served here by a few lines that follow the
documented contract (r1det/manager/dialogue.py: ``train``, ``status`` JSON with ``state`` and
``last_trained``), so the state changes are checked end to end over the bus.
"""
from __future__ import annotations

import json
import threading

import pytest

from r1det.bus import Bottle, connect
from tests.conftest import wait_until


def status(client) -> dict:
    reply = client.call("status")
    assert reply.startswith("ok "), reply
    return json.loads(reply[3:])


@pytest.fixture
def app(procs, node):
    procs.module("sim", "rate=30", "cameras=head", node=node, timeout=120)
    procs.module("gaze", node=node)
    procs.module("manager", "poll_period=0.1", node=node)
    assert connect(node, "/r1sim/joints:o", "/gaze/joints:i")["ok"]
    assert connect(node, "/gaze/cmd:o", "/r1sim/head/cmd:i")["ok"]
    gaze = node.rpc_client("/gaze/rpc", timeout=10)
    wait_until(lambda: status(gaze)["home"] is not None, 20, what="gaze reads the head pose")
    return node.rpc_client("/manager/rpc", timeout=15), gaze


def test_sentences_reach_the_gaze_and_unknown_ones_get_the_list(app, node):
    manager, gaze = app
    speak = node.in_port("/t/speak:i", Bottle, strict=True, connect=["/manager/speak:o"])
    assert status(manager)["state"] == "inference"
    assert manager.call("Look around!") == "ok Ok, I look around"
    assert status(gaze)["mode"] == "look-around"
    assert manager.call("return to home position") == "ok Ok, I return to my home position"
    assert status(gaze)["mode"] == "home"
    said = [speak.read(timeout=5).values[0] for _ in range(2)]
    assert said == ["Ok, I look around", "Ok, I return to my home position"]

    reply = manager.call("make me a sandwich")
    assert reply.startswith("fail I did not understand 'make me a sandwich'. I understand: ")
    for form in ("have a look at this <object>", "forget all objects", "explore the table", "see you soon"):
        assert form in reply
    assert manager.call("stop refinement") == "fail I am not refining now"
    assert manager.call("what's this?").startswith("fail I cannot see anything")
    help_text = manager.call("help")
    assert "where is the <object>" in help_text and "status" in help_text

    # a typed sentence on the command port works like the RPC line
    cmd = node.out_port("/t/cmd:o", Bottle, strict=True)
    assert connect(node, "/t/cmd:o", "/manager/cmd:i")["ok"]
    wait_until(cmd.has_readers, what="manager listens to the command port")
    cmd.write(Bottle.parse("look around"))
    wait_until(lambda: status(gaze)["mode"] == "look-around", 10, what="gaze looking around")
    assert status(manager)["sentences"] >= 1


def test_missing_modules_fail_clearly_and_training_changes_state(app, node):
    manager, gaze = app
    reply = manager.call("have a look at this mug")
    assert reply.startswith("fail Sorry, the detector is not running (no RPC port /detection/rpc")
    assert status(manager)["state"] == "inference"

    # the detector's RPC contract, served here (the detector module is built elsewhere)
    calls: list[str] = []
    det = {"state": "inference", "last_trained": ""}
    lock = threading.Lock()

    def detector(line: str) -> str:
        with lock:
            calls.append(line)
            if line.startswith("train "):
                det["state"] = "train"
                return "ok training"
            if line == "status":
                return "ok " + json.dumps(det)
            return "ok"
    node.rpc_server("/detection/rpc", detector)

    assert manager.call("Have a look at this mug 3.") == "ok Let me have a look at the mug 3"
    assert status(manager)["state"] == "supervised_train" and status(manager)["training"] == "mug_3"
    assert status(gaze)["mode"] == "track-blob"
    assert manager.call("look around").startswith("fail I am learning the mug 3 now")
    wait_until(lambda: calls.count("status") >= 2, 10, what="manager polls the detector")
    with lock:
        det.update(state="inference", last_trained="mug_3")
    wait_until(lambda: status(manager)["state"] == "inference", 10, what="training finished")
    assert status(manager)["last_reply"] == "ok Excellent, now I know the mug 3"
    assert status(gaze)["mode"] == "home"
    assert "train mug_3" in calls

    # exploring needs the explorer too: it is absent, so the refinement is undone and the state stays
    reply = manager.call("explore the table")
    assert reply.startswith("fail Sorry, the explorer is not running (no RPC port /exploration/rpc")
    assert calls[-2:] == ["start refinement", "stop refinement"]
    assert status(manager)["state"] == "inference"
