"""The manager as a real process, with the real simulator and gaze processes on loopback.

Sentences over RPC and on ``/manager/cmd:i`` reach the gaze; what the robot says comes out on
``/manager/speak:o``; a missing detector or explorer gives a clear ``fail`` at once; with the real
blobber and detector processes, "have a look at this X" moves the manager through Supervised train and
back once the detector has learned X. With fake peers (RPC servers in the test process), the events of
``/manager/refine:i`` drive the refinement to its update, a dying peer ends it clearly, and
``/manager/blob:i`` makes "what is this" name the object on the closest blob.
"""
from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest

from r1det.bus import Bottle, Detections, connect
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

    # exploring needs the selector, tracker and explorer too: the selector (started after the detector) is
    # absent, so the refinement is undone and the state stays
    reply = manager.call("explore the table")
    assert reply.startswith("fail Sorry, the selector is not running (no RPC port /WSModule/rpc")
    assert status(detector)["state"] == "inference"  # "start refinement" was undone by "stop refinement"
    assert status(manager)["state"] == "inference"


# ---------------------------------------------------------------- the refinement and "what is this", fake peers
class FakePeers:
    """RPC servers in the test process on the ports of the manager's refinement peers: each records its
    commands, answers ``ok`` (``status``: ``ok <JSON>``), and the detector's status is ``detector``."""

    PORTS = {"detector": "/detection/rpc", "selector": "/WSModule/rpc", "tracker": "/AnnotationsPropagator/rpc",
             "explorer": "/exploration/rpc", "gaze": "/gaze/rpc"}

    def __init__(self, node) -> None:
        self.calls: list[tuple[str, str]] = []
        self.detector: dict = {"state": "inference", "last_error": ""}
        self.hung: set[str] = set()          # peers whose commands (but status) hang until `release` is set
        self.release = threading.Event()
        self.servers = {peer: node.rpc_server(port, self._handler(peer)) for peer, port in self.PORTS.items()}

    def _handler(self, peer: str):
        def answer(line: str) -> str:
            if line == "status":
                return "ok " + json.dumps(self.detector if peer == "detector" else {"state": "running"})
            self.calls.append((peer, line))
            if peer in self.hung:
                self.release.wait(60)
            if line == "stop refinement":
                return "ok updating the model with 3 annotated frames"
            return "ok"
        return answer

    def sent(self) -> list[tuple[str, str]]:
        return [c for c in self.calls if c[0] != "gaze"]


@pytest.fixture
def lone(procs, node):
    """The manager alone with fake peers; its speech port and an out port on /manager/refine:i."""
    peers = FakePeers(node)
    procs.module("manager", "poll_period=0.1", "max_poll_failures=2", node=node)
    speak = node.in_port("/t/speak:i", Bottle, strict=True, connect=["/manager/speak:o"])
    refine = node.out_port("/t/refine:o", Bottle, strict=True)
    assert connect(node, "/t/refine:o", "/manager/refine:i")["ok"]
    wait_until(refine.has_readers, what="manager listens to /manager/refine:i")
    return node.rpc_client("/manager/rpc", timeout=15), peers, speak, refine


def hear(speak, text: str, timeout: float = 20.0) -> list[str]:
    """What the robot says until ``text`` (which must come)."""
    said: list[str] = []
    while text not in said:
        msg = speak.read(timeout=timeout)
        assert msg is not None, f"never said {text!r}; said {said}"
        said.append(msg.values[0])
    return said


def test_refinement_story_over_the_refine_port(lone):
    manager, peers, speak, refine = lone
    peers.detector = {"state": "refine", "last_error": "", "last_refinement": None}
    assert manager.call("explore the table") == "ok Ok, I am going to explore the table"
    assert peers.sent() == [("detector", "start refinement"), ("selector", "refine"), ("tracker", "propagate"),
                            ("explorer", "start")]
    assert status(manager)["state"] == "weakly_supervised_train"
    refine.write(Bottle(values=["dance"]))  # not an event: dropped and counted
    refine.write(Bottle(values=["step", 1, 2, "look left"]))
    refine.write(Bottle(values=["pause", "no_tracks"]))
    assert hear(speak, "I am not sure about what I see, can you help me?")[-1].startswith("I am not sure")
    refine.write(Bottle(values=["resume"]))
    wait_until(lambda: status(manager)["paused"] is None and status(manager)["refine_events"]["taken"] == 3,
               what="pause, resume and step taken")
    assert status(manager)["exploration"] == {"step": 1, "steps": 2, "name": "look left"}
    assert status(manager)["refine_events"]["bad"] == 1

    refine.write(Bottle(values=["finished", 2]))
    hear(speak, "I have finished exploring the table; I keep the 3 annotated images gathered so far and update my "
                "model with them")
    assert status(manager)["state"] == "refinement_update"
    assert peers.sent()[4:] == [("explorer", "stop"), ("selector", "stop"), ("tracker", "stop"),
                                ("detector", "stop refinement")]
    peers.detector = {"state": "inference", "last_error": "",
                      "last_refinement": {"images": 3, "by": {"self": 1, "tracker": 1, "teacher": 1}, "refused": 0,
                                          "seconds": 0.5}}
    hear(speak, "I updated my model with 3 new images (1 from you)")
    assert status(manager)["state"] == "inference" and ("gaze", "home") in peers.calls


def test_a_peer_dying_mid_refinement_is_said_and_the_update_requested(lone):
    manager, peers, speak, refine = lone
    peers.detector = {"state": "refine", "last_error": "", "last_refinement": None}
    assert manager.call("explore").startswith("ok")
    peers.servers["tracker"].close()  # the tracker dies
    said = hear(speak, "I lost contact with the tracker, so I stopped exploring; I keep the 3 annotated images "
                       "gathered so far and update my model with them")
    assert not any("not sure" in s for s in said)
    assert ("detector", "stop refinement") in peers.sent() and status(manager)["state"] == "refinement_update"
    peers.detector = {"state": "inference", "last_error": "", "last_refinement": {"images": 3, "by": {"self": 3}}}
    hear(speak, "I updated my model with 3 new images (0 from you)")
    assert status(manager)["state"] == "inference"


def test_what_is_this_names_the_object_on_the_blob(lone, node):
    manager, _, _, _ = lone
    dets = node.out_port("/t/dets:o", Detections)
    blob = node.out_port("/t/blob:o", Detections)
    assert connect(node, "/t/dets:o", "/manager/dets:i")["ok"] and connect(node, "/t/blob:o", "/manager/blob:i")["ok"]
    wait_until(lambda: dets.has_readers() and blob.has_readers(), what="manager reads dets and blob")
    upper, centre, held = [130, 10, 190, 70], [140, 100, 180, 140], [125, 5, 195, 85]

    def ask(with_blob: bool, blob_boxes=(held,)) -> str:
        now = time.time()
        dets.write(Detections(stamp=now, image_seq=7, boxes=np.array([upper, centre], np.float32),
                              scores=[0.55, 0.9], labels=["mug_1", "book_4"], classes=["book_4", "mug_1"],
                              width=320, height=240))
        if with_blob:
            blob.write(Detections(stamp=now, image_seq=7, boxes=np.array(blob_boxes, np.float32),
                                  scores=[1.0] * len(blob_boxes), labels=["blob"] * len(blob_boxes),
                                  classes=["blob"], width=320, height=240))
        return manager.call("what is this")

    wait_until(lambda: ask(False) == "ok It is the book 4", what="the centre rule without a blob")
    wait_until(lambda: ask(True) == "ok It is the mug 1", what="the object on the blob named")
    ask(True, blob_boxes=(held, centre))  # two boxes: not a blob message, dropped and counted
    wait_until(lambda: status(manager)["blobs"]["dropped"] == 1, what="bad blob counted")


def test_a_hung_peer_gets_a_clear_failure_within_the_rpc_timeout(procs, node):
    """The explorer's RPC server takes the call and never answers: "explore the table" fails after rpc_timeout
    (1 s) with a sentence naming the explorer, what was started is undone, and the manager answers meanwhile."""
    peers = FakePeers(node)
    peers.hung.add("explorer")
    procs.module("manager", "poll_period=0.1", "rpc_timeout=1.0", node=node)
    manager = node.rpc_client("/manager/rpc", timeout=15)
    try:
        t0 = time.monotonic()
        reply = manager.call("explore the table")
        took = time.monotonic() - t0
        assert reply.startswith("fail") and "explorer" in reply, reply
        assert took < 10, f"{took:.1f} s for a 1 s timeout"
        assert status(manager)["state"] == "inference"
        started = [("detector", "start refinement"), ("selector", "refine"), ("tracker", "propagate"),
                   ("explorer", "start")]
        assert peers.sent()[:4] == started
        undone = [c for c in peers.sent()[4:] if c[0] != "explorer"]
        assert undone == [("tracker", "stop"), ("selector", "stop"), ("detector", "stop refinement")], peers.sent()
    finally:
        peers.release.set()
