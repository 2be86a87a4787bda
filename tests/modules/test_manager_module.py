"""The manager as a real process, with the real simulator and gaze processes on loopback.

Sentences over RPC and on ``/manager/cmd:i`` reach the gaze; what the robot says comes out on
``/manager/speak:o``; a missing detector or explorer gives a clear ``fail`` at once; with the real
blobber and detector processes, "have a look at this X" moves the manager through Supervised train and
back once the detector has learned X.
"""
from __future__ import annotations

import pytest

from r1det.bus import Bottle, connect
from tests.helpers import wait_until


def status(client) -> dict:
    return client.ask("status")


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
    assert status(manager)["sentences"] == 6  # the five RPC sentences above and the typed one (help is no sentence)


def test_missing_modules_fail_clearly_and_training_changes_state(app, node, procs):
    manager, gaze = app
    reply = manager.call("have a look at this mug")
    assert reply.startswith("fail Sorry, the detector is not running (no RPC port /detection/rpc")
    assert status(manager)["state"] == "inference"

    # the real detector, learning from the real blobber's boxes on the simulator's frames
    procs.module("blobber", node=node)
    procs.module("detector", "train_frames=45", name="detection", node=node, timeout=120)
    for src, dst in (("/r1sim/head/depthImage:o", "/blobExtractor/depth:i"), ("/blobExtractor/roi:o", "/gaze/blob:i"),
                     ("/r1sim/head/rgbImage:o", "/detection/img:i"),
                     ("/blobExtractor/roi:o", "/detection/annotations:i"), ("/detection/dets:o", "/manager/dets:i")):
        assert connect(node, src, dst)["ok"], (src, dst)
    detector = node.rpc_client("/detection/rpc", timeout=15)
    # settings: the runtime's set/get, checked against the config's field types (here before teaching)
    assert detector.call("set nms_iou 0.4") == "ok nms_iou = 0.4" and detector.ask("get nms_iou") == 0.4
    assert detector.call("set train_frames 45") == "ok train_frames = 45"
    assert detector.call("set train_frames 2.5").startswith("fail train_frames")
    assert detector.call("set colour 1").startswith("fail unknown parameter 'colour'")
    assert detector.call("set autosave_dataset false") == "ok autosave_dataset = false"
    assert detector.ask("get autosave_dataset") is False  # not bool("false")
    assert detector.call("set threads 4").startswith("fail parameter 'threads' cannot change at run time")
    assert manager.call("set poll_period 0.1") == "ok poll_period = 0.1"
    assert manager.call("set width 640").startswith("fail parameter 'width' cannot change")
    obj = "mug_10"  # a test object, shown in hand
    assert node.rpc_client("/sim/rpc", timeout=30).call(f"scene handheld {obj} mixed").startswith("ok")
    assert manager.call("Have a look at this mug 10.") == "ok Let me have a look at the mug 10"
    assert status(manager)["state"] == "supervised_train" and status(manager)["training"] == obj
    assert status(detector)["state"] == "train" and status(detector)["collecting"]["label"] == obj
    assert detector.call("set train_timeout 90") == "ok train_timeout = 90.0"  # settings change in every state
    assert status(gaze)["mode"] == "track-blob"
    assert manager.call("look around").startswith("fail I am learning the mug 10 now")
    wait_until(lambda: status(manager)["state"] == "inference", 90, 0.2, what="training finished")
    assert status(manager)["last_reply"] == "ok Excellent, now I know the mug 10"
    assert status(detector)["last_trained"] == obj and status(detector)["classes"] == [obj]
    worker = status(detector)["workers"]["detector"]  # the runtime's worker scores and trains
    assert worker["running"] and worker["steps"] > 0 and worker["errors"] == 0
    assert status(gaze)["mode"] == "track-blob"  # still looking at the object in the hand

    # exploring needs the explorer too: it is absent, so the refinement is undone and the state stays
    reply = manager.call("explore the table")
    assert reply.startswith("fail Sorry, the explorer is not running (no RPC port /exploration/rpc")
    assert status(detector)["state"] == "inference"  # "start refinement" was undone by "stop refinement"
    assert status(manager)["state"] == "inference"
