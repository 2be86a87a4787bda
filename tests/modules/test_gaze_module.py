"""The gaze module as a real process with the real simulator and blobber: ``track-blob`` brings the
hand-held object toward the image centre, ``home`` brings the neck back, ``stop`` stops commanding."""
from __future__ import annotations

import math

import numpy as np
import pytest

from r1det.bus import Detections, Joints, connect
from tests.helpers import wait_until

CENTRE = np.array([159.5, 119.5])  # 320×240 image, 0-based pixel centres
OBJECT = "mug_10"                  # a small test object: its blob stays within the blobber's area limits


@pytest.fixture
def rig(procs, node):
    """sim (head camera only, real time) → blobber → gaze → sim head, all wired on the bus."""
    procs.module("sim", "rate=30", "cameras=head", f"scene=handheld:{OBJECT}:rotation2d", node=node, timeout=120)
    procs.module("blobber", node=node)
    procs.module("gaze", node=node)
    for src, dst in (("/r1sim/head/depthImage:o", "/blobExtractor/depth:i"),
                     ("/blobExtractor/roi:o", "/gaze/blob:i"),
                     ("/r1sim/joints:o", "/gaze/joints:i"),
                     ("/gaze/cmd:o", "/r1sim/head/cmd:i")):
        assert connect(node, src, dst)["ok"], (src, dst)
    gaze = node.rpc_client("/gaze/rpc", timeout=10)
    wait_until(lambda: gaze_status(gaze)["home"] is not None, 20, what="gaze reads the head pose")
    return gaze


def gaze_status(client) -> dict:
    return client.ask("status")


def blob_offset(port) -> float:
    """Distance in pixels from the latest blob centre to the image centre."""
    msg = wait_until(lambda: port.read(timeout=2), 10, what="a blob")
    assert len(msg.boxes) == 1
    x1, y1, x2, y2 = msg.boxes[0]
    return float(np.hypot((x1 + x2) / 2 - CENTRE[0], (y1 + y2) / 2 - CENTRE[1]))


def test_track_blob_centres_the_object_and_home_returns(rig, node):
    gaze = rig
    home = gaze_status(gaze)["home"]
    blobs = node.in_port("/t/blob:i", Detections, connect=["/blobExtractor/roi:o"])
    joints = node.in_port("/t/joints:i", Joints, connect=["/r1sim/joints:o"])
    # turn the head away (gaze is stopped, so it does not fight): the object moves right in the image
    push = node.out_port("/t/head:o", Joints)
    assert connect(node, "/t/head:o", "/r1sim/head/cmd:i")["ok"]
    wait_until(push.has_readers, what="sim listens to the test's head port")
    away = {"neck_pitch": home["pitch"] - 0.08, "neck_yaw": home["yaw"] + 0.2}
    push.write(Joints(names=list(away), positions=list(away.values())))

    def at(pose, tol=0.02):
        j = joints.read(timeout=5).as_dict()
        return all(abs(j[k] - v) < tol for k, v in pose.items())
    wait_until(lambda: at(away), 15, what="head turned away")
    blobs.read(timeout=1)
    start = blob_offset(blobs)
    assert start > 40, f"the object should start off-centre, offset {start:.1f} px"

    assert gaze.call("track-blob") == "ok tracking the blob"
    wait_until(lambda: blob_offset(blobs) < start / 3, 20, what="blob centred by the gaze")
    status = gaze_status(gaze)
    assert status["mode"] == "track-blob" and status["servo_steps"] > 0 and not status["lost"]
    assert status["pose"]["yaw"] < away["neck_yaw"] - 0.05  # the neck turned back toward the object

    assert gaze.call("home") == "ok going home"
    wait_until(lambda: at({"neck_pitch": home["pitch"], "neck_yaw": home["yaw"]}), 15, what="neck at home")
    assert gaze.call("stop") == "ok stopped"
    before = gaze_status(gaze)
    wait_until(lambda: gaze_status(gaze)["updates"] > before["updates"] + 5, what="gaze keeps running")
    assert gaze_status(gaze)["commands_sent"] == before["commands_sent"]  # stopped: no more head commands


def test_rpc_errors_and_look_around(procs, node):
    procs.module("gaze", "home=[0.1, 0.0]", node=node)
    gaze = node.rpc_client("/gaze/rpc", timeout=10)
    cmd = node.in_port("/t/cmd:i", Joints, connect=["/gaze/cmd:o"])
    assert gaze.call("look").startswith("fail usage: look <label>")
    assert gaze.call("look (mug_3 mug_4)").startswith("fail usage: look <label> (one word")  # a list, no label
    assert gaze.call("look 5").startswith("fail usage: look <label> (one word")
    assert gaze.call("home now").startswith("fail usage: home")
    assert gaze.call("fly").startswith("fail unknown command 'fly'")
    assert gaze.call("set gain 0.5") == "ok gain = 0.5" and gaze_status(gaze)["config"]["gain"] == 0.5
    assert gaze.call("set gain 0").startswith("fail gain:")  # GazeConfig's own check
    assert gaze.call("look mug_3") == "ok looking at mug_3"
    assert gaze_status(gaze)["mode"] == "look" and gaze_status(gaze)["label"] == "mug_3"
    assert gaze.call("look-around") == "ok looking around"
    yaws = []

    def swept():
        msg = cmd.read(timeout=2)
        if msg is not None:
            yaws.append(msg.as_dict()["neck_yaw"])
        return len(yaws) > 5 and max(yaws) - min(yaws) > math.radians(3)
    wait_until(swept, 15, what="the look-around scan moves the yaw target")
    assert max(abs(y) for y in yaws) <= math.radians(80) + 1e-9


def test_look_centres_a_detection_and_lost_target_goes_home(procs, node):
    """Bus only (no simulator): head poses and detections written by the test, targets read back."""
    procs.module("gaze", "home=[0.1, 0.0]", "lost_timeout=1.0", node=node)
    gaze = node.rpc_client("/gaze/rpc", timeout=10)
    cmd = node.in_port("/t/cmd:i", Joints, connect=["/gaze/cmd:o"])
    joints = node.out_port("/t/joints:o", Joints)
    dets = node.out_port("/t/dets:o", Detections)
    assert connect(node, "/t/joints:o", "/gaze/joints:i")["ok"]
    assert connect(node, "/t/dets:o", "/gaze/dets:i")["ok"]
    wait_until(lambda: joints.has_readers() and dets.has_readers(), what="gaze listens")
    assert gaze.call("look mug") == "ok looking at mug"
    seq = [0]

    def target_after_detection():
        seq[0] += 1
        joints.write(Joints(seq=seq[0], names=["neck_pitch", "neck_yaw"], positions=[0.0, 0.0]))
        dets.write(Detections(image_seq=seq[0], boxes=np.array([[0, 0, 20, 20], [250, 150, 290, 190]], np.float32),
                              scores=[0.9, 0.8], labels=["cup", "mug"], classes=["cup", "mug"]))
        msg = cmd.read(timeout=1)
        return msg.as_dict() if msg is not None and msg.as_dict()["neck_yaw"] != 0.0 else None
    t = wait_until(target_after_detection, 10, what="a target from the mug detection")
    assert t["neck_yaw"] < 0 and t["neck_pitch"] > 0  # the mug is right of and below the centre
    # the mug is gone: after lost_timeout the head is sent home and the status says so
    wait_until(lambda: gaze_status(gaze)["lost"], 10, what="target lost")

    def home_target():
        msg = cmd.read(timeout=1)
        return msg is not None and msg.as_dict() == pytest.approx({"neck_pitch": 0.1, "neck_yaw": 0.0})
    wait_until(home_target, 5, what="the home target on /gaze/cmd:o")
    assert gaze_status(gaze)["mode"] == "look"  # still looking for the mug, from home
