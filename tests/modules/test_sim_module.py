"""The sim module as a real process: frames stream to another process with matching seq/stamp,
joint commands move the head within limits, RPC switches scenes."""
from __future__ import annotations

import numpy as np
import pytest

from r1det.bus import GroundTruth, Image, Joints
from tests.helpers import wait_until


@pytest.fixture
def sim(procs, node):
    return procs.module("sim", "rate=0", node=node, timeout=120)


def read_frame(readers, timeout=10):
    """One message from each reader (``port.read``-like callables), all of the same seq.

    The ports connect at slightly different moments and a strict queue may drop under load, so the
    readers behind the newest seq read on until they reach it (or pass it, which raises the target)."""
    msgs = [read(timeout=timeout) for read in readers]
    for _ in range(500):
        assert all(m is not None for m in msgs)
        newest = max(m.seq for m in msgs)
        if all(m.seq == newest for m in msgs):
            return msgs
        msgs = [m if m.seq == newest else read(timeout=timeout) for read, m in zip(readers, msgs)]
    raise AssertionError("ports never delivered the same seq")


def test_sim_streams_frames_with_matching_seq_and_stamp(sim, node):
    rgb = node.in_port("/t/rgb:i", Image, strict=True, connect=["/r1sim/head/rgbImage:o"])
    depth = node.in_port("/t/depth:i", Image, strict=True, connect=["/r1sim/head/depthImage:o"])
    gt = node.in_port("/t/gt:i", GroundTruth, strict=True, connect=["/r1sim/gt:o"])
    torso = node.in_port("/t/torso:i", Image, strict=True, connect=["/r1sim/torso/rgbImage:o"])

    def head_gt(timeout):  # the port carries the head's and the torso's ground truth of each frame
        for _ in range(4):  # bounded: the two cameras' messages alternate
            g = gt.read(timeout=timeout)
            if g is None or g.camera == "head":
                return g
        raise AssertionError("no head ground truth among 4 messages of /r1sim/gt:o")

    r, d, t, g = read_frame([rgb.read, depth.read, torso.read, head_gt])
    assert r.stamp == d.stamp == t.stamp == g.stamp
    assert r.data.shape == (240, 320, 3) and d.data.shape == (240, 320) and d.encoding == "depth32f"
    assert g.image_seq == g.seq
    assert len(g.labels) == 1  # the default scene: one hand-held object
    # the held object is the closest thing: the median depth inside its box is nearer than the frame's
    x1, y1, x2, y2 = g.boxes[0].astype(int)
    inside = d.data[y1:y2, x1:x2]
    assert np.median(inside[inside > 0]) < np.median(d.data[d.data > 0])


def test_joint_commands_are_clamped_and_move_the_head(sim, node):
    cmd = node.out_port("/t/head:o", Joints)
    joints = node.in_port("/t/joints:i", Joints, connect=["/r1sim/joints:o"])
    from r1det.bus import connect

    assert connect(node, "/t/head:o", "/r1sim/head/cmd:i")["ok"]
    wait_until(cmd.has_readers, what="sim listens to the command port")
    cmd.write(Joints(names=["neck_yaw", "neck_pitch"], positions=[5.0, 0.2]))  # yaw far beyond +80°

    def settled():
        j = joints.read(timeout=5).as_dict()
        return j if abs(j["neck_yaw"] - np.deg2rad(80)) < 0.02 else None
    j = wait_until(settled, 30, what="neck_yaw at its +80° limit")
    assert j["neck_yaw"] <= np.deg2rad(80) + 1e-3


def test_sim_rpc_scenes_and_errors(sim, node):
    client = node.rpc_client("/sim/rpc", timeout=30)
    reply = client.call("scene table 1 B")
    assert reply.startswith("ok scene table")
    gt = node.in_port("/t/gt:i", GroundTruth, connect=["/r1sim/gt:o"])
    objects_line = client.call("objects").splitlines()
    group1 = [line.split()[0] for line in objects_line[1:] if line.split()[2:] == ["test", "1"]]
    assert len(group1) == 4 and set(reply.split()[3:]) == set(group1)

    def table_gt():
        g = gt.read(timeout=5)
        return g if g.camera == "head" and set(g.labels) == set(group1) else None
    wait_until(table_gt, 30, what="ground truth of the table scene")
    assert client.call("scene table 7 A").startswith("fail group must be")
    assert client.call("scene handheld nothing_9").startswith("fail unknown object")
    assert client.call("scene fly").startswith("fail usage: scene")
    assert client.call("rate -1").startswith("fail usage: rate")
    assert client.call("pause") == "ok paused"
    status = client.ask("status")
    assert status["paused"] and status["scene"]["kind"] == "table"
    assert client.call("resume") == "ok resumed" and client.call("reset") == "ok reset"
    for cmd in ("objects", "pause", "resume", "reset"):  # a wrong arity is refused, not taken (a fuzz found it)
        assert client.call(f"{cmd} now 2") == f"fail usage: {cmd} (no arguments)"
    assert not client.ask("status")["paused"]


def test_the_module_config_is_a_sim_config():
    """Every simulator setting is a module setting, checked by SimConfig's own rules."""
    from r1det.config import library_config
    from r1det.modules.sim import SimModuleConfig
    from r1det.sim import SimConfig

    cfg = SimModuleConfig(width=640, height=480, min_visible_px=50, rate=0)
    assert library_config(SimConfig, cfg) == SimConfig(width=640, height=480, min_visible_px=50)
    with pytest.raises(ValueError, match="image size"):
        SimModuleConfig(width=5000)
    with pytest.raises(ValueError, match="cameras"):
        SimModuleConfig(cameras=("head", "belly"))
