"""The supervised phase end to end: the shipped demo application (router, sim, blobber, gaze, detector,
manager as real processes) learns three objects through the manager's RPC port, names each on fresh
frames of another motion, forgets one, and keeps what it learned when the detector is killed and restarted.
The objects are the first three of test group 0, the demo's; the detector's accuracy over all 21 objects is
measured by ``r1det bench detector`` (per-class AP in docs/benchmarks.md), not here.
"""
from __future__ import annotations

import signal
import time

import pytest

from r1det.bus import Detections, Image, names
from tests.e2e.demo_app import FLOW_BUDGET, LEARN_BUDGET, hang_guard, launch_demo, status
from tests.helpers import wait_until

TRAIN_FRAMES = 150  # as in the paper and the demo


@pytest.fixture
def app(bus, tmp_path, monkeypatch):
    yield from launch_demo(bus, tmp_path, monkeypatch,
                           detection={"train_frames": TRAIN_FRAMES, "max_rate": 8.0, "train_timeout": LEARN_BUDGET},
                           manager={"poll_period": 0.2, "train_timeout": LEARN_BUDGET})


def taught(manager, sim, obj: str, motion: str, seed: int) -> str:
    assert sim.call(f"scene handheld {obj} {motion} {seed}").startswith("ok")
    time.sleep(0.5)  # the gaze finds the blob
    spoken = obj.replace("_", " ")
    assert manager.call(f"have a look at this {spoken}") == f"ok Let me have a look at the {spoken}"
    wait_until(lambda: status(manager)["state"] == "inference", LEARN_BUDGET + 30, 0.2, what=f"learning {obj}")
    return status(manager)["last_reply"]


def answers(manager, sim, obj: str, seed: int, tries: int = 5) -> list[str]:
    """"what is this", asked ``tries`` times 1 s apart, while the teacher shows ``obj`` in another motion
    (2D rotation, another seed) than the one it was taught with."""
    assert sim.call(f"scene handheld {obj} rotation2d {seed}").startswith("ok")
    time.sleep(2.0)  # fresh detections of the new scene
    replies = []
    for _ in range(tries):
        replies.append(manager.call("what is this"))
        time.sleep(1.0)
    return replies


def named(replies: list[str], obj: str, objects: list[str]) -> bool:
    """Named right more often than any other object (a moving object may be mistaken at an instant)."""
    def count(o: str) -> int:
        return replies.count(f"ok It is the {o.replace('_', ' ')}")
    return count(obj) >= 1 and all(count(obj) > count(o) for o in objects if o != obj)


# 3 objects; then: 3 flows, 4 namings (about 10 s each), garbage (10 s), the restart (180 s, then a reload)
@hang_guard(objects=3, waits=3 * FLOW_BUDGET + 4 * 10 + 10 + 180 + LEARN_BUDGET)
def test_teach_three_objects_name_them_forget_one_and_survive_a_detector_restart(app, node):
    sim = node.rpc_client("/sim/rpc", timeout=30)
    manager = node.rpc_client("/manager/rpc", timeout=30)
    detector = node.rpc_client("/detection/rpc", timeout=30)
    catalog = [line.split() for line in sim.call("objects").splitlines()[1:]]
    objects = [words[0] for words in catalog if words[2:] == ["test", "0"]][:3]
    assert len(objects) == 3

    # nothing learned yet (asked until the detector's first detections have reached the manager)
    wait_until(lambda: manager.call("what is this") == "ok I don't know", FLOW_BUDGET, 0.5,
               what="detections reach the manager")
    for k, obj in enumerate(objects):
        spoken = obj.replace("_", " ")
        assert taught(manager, sim, obj, "mixed", k) == f"ok Excellent, now I know the {spoken}"
    st = status(detector)
    assert st["classes"] == objects and [r["label"] for r in st["learned"]] == objects
    assert all(r["frames"] == TRAIN_FRAMES for r in st["learned"])

    # detections stream, drawn images too, each with the seq of its frame
    dets = node.in_port("/t/dets:i", Detections, connect=["/detection/dets:o"])
    drawn = node.in_port("/t/img:i", Image, connect=["/detection/img:o"])
    msg = wait_until(lambda: (m := dets.read(timeout=0.5)) is not None and m.image_seq >= 0 and m, FLOW_BUDGET,
                     what="detections")
    assert msg.classes == objects
    assert wait_until(lambda: drawn.read(timeout=0.5), FLOW_BUDGET, what="drawn image").data.shape == (240, 320, 3)

    for k, obj in enumerate(objects):
        replies = answers(manager, sim, obj, 100 + k)
        assert named(replies, obj, objects), (obj, replies)

    gone = objects[0]
    assert manager.call(f"forget the {gone.replace('_', ' ')}") == f"ok Ok, I forgot the {gone.replace('_', ' ')}"
    assert status(detector)["classes"] == objects[1:]
    spoken = gone.replace('_', ' ')
    assert manager.call(f"where is the {spoken}").startswith(f"fail I don't know the {spoken}")

    # garbage on the detector's ports is dropped and counted, never a crash
    before = status(detector)["dropped_bad"]
    for source in ("/r1sim/head/rgbImage:o", "/blobExtractor/roi:o"):  # what the detector listens to
        node.session.put(names.data_key(node.namespace, source), b"\x00garbage")
    wait_until(lambda: status(detector)["dropped_bad"] >= before + 2, 10, what="garbage counted")

    # the detector dies; the launcher restarts it and it reloads its last model
    child = next(c for c in app.children if c.spec.name == "detection")
    child.proc.send_signal(signal.SIGKILL)
    wait_until(lambda: (app.watch_once(), child.state == "running" and child.restarts == 1)[1], 180, 0.5,
               what="the detector restarted")
    assert status(detector)["classes"] == objects[1:]
    replies = answers(manager, sim, objects[2], 200)
    assert named(replies, objects[2], objects[1:]), replies
