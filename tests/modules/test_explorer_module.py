"""The explorer as a real process driving the real simulator: steps reached in order then ``finished`` on
``/exploration/events:o``, the joints at the last step's targets; a ``pause`` on the command port holds
the pose mid-move (the joints stop changing) and ``resume`` finishes the walk; bad commands are counted; a
view is held until the frames scored there (``/exploration/scored:i``) reach the trajectory's ``frames``, or
for ``max_dwell`` seconds when none come."""
from __future__ import annotations

import math

import numpy as np
import pytest

from r1det.bus import Bottle, Detections, Joints, connect
from tests.helpers import wait_until

TRAJECTORY = """
tolerance_deg = 1.5
tolerance_m = 0.005
timeout = 8.0
[[steps]]
name = "centre"
dwell = 0.5
[steps.joints]
neck_pitch = 30.0
neck_yaw = 0.0
torso_yaw = 0.0
[[steps]]
name = "swing"        # a long move: the test pauses in the middle of it
dwell = 0.5
[steps.joints]
neck_yaw = 70.0
torso_yaw = -50.0
[[steps]]
name = "up"
dwell = 0.5
[steps.joints]
torso_heave = 0.1
neck_yaw = 10.0
torso_yaw = 0.0
neck_pitch = 40.0
"""
#: two views, each held until 4 frames are scored there, at most 8 s: the test scores the first view's frames
#: and none of the second's
SCORED = """
tolerance_deg = 1.5
tolerance_m = 0.005
timeout = 8.0
frames = 4
max_dwell = 8.0
[[steps]]
name = "centre"
dwell = 0.2
[steps.joints]
neck_pitch = 30.0
neck_yaw = 0.0
torso_yaw = 0.0
[[steps]]
name = "left"
dwell = 0.2
[steps.joints]
neck_yaw = 20.0
"""
UP = {"torso_heave": 0.1, "neck_yaw": math.radians(10), "torso_yaw": 0.0, "neck_pitch": math.radians(40)}
SWING = {"neck_yaw": math.radians(70), "torso_yaw": math.radians(-50)}


@pytest.fixture
def rig(procs, node, tmp_path):
    """sim (table scene, head camera only, real time) ⇄ explorer, wired as in the refinement manifest."""
    path = tmp_path / "trajectory.toml"
    path.write_text(TRAJECTORY)
    procs.module("sim", "rate=30", "cameras=head", "scene=table:0:A", node=node, timeout=120)
    procs.module("explorer", f"trajectory={path}", name="exploration", node=node)
    for src, dst in (("/exploration/torso:o", "/r1sim/torso/cmd:i"), ("/exploration/head:o", "/r1sim/head/cmd:i"),
                     ("/r1sim/joints:o", "/exploration/joints:i")):
        assert connect(node, src, dst)["ok"], (src, dst)
    events = node.in_port("/t/events:i", Bottle, strict=True, connect=["/exploration/events:o"])
    joints = node.in_port("/t/joints:i", Joints, connect=["/r1sim/joints:o"])
    command = node.out_port("/t/command:o", Bottle, strict=True)
    assert connect(node, "/t/command:o", "/exploration/command:i")["ok"]
    wait_until(command.has_readers, what="the explorer listens to the test's command port")
    explorer = node.rpc_client("/exploration/rpc", timeout=10)
    wait_until(lambda: explorer.ask("status")["measured_deg"], 20, what="the explorer reads the joints")
    return explorer, events, joints, command, node.rpc_client("/sim/rpc", timeout=10)


def next_event(events) -> list:
    msg = events.read(timeout=20)
    assert msg is not None, "no event on /exploration/events:o within 20 s"
    return msg.values


def pose(joints) -> dict[str, float]:
    return wait_until(lambda: joints.read(timeout=2), 10, what="a joint reading").as_dict()


def test_walks_the_trajectory_pauses_mid_move_and_finishes(rig):
    explorer, events, joints, command, sim = rig
    assert explorer.call("pause").startswith("fail not running (idle)")
    assert explorer.call("start") == "ok exploring: 3 steps, 1.5 s of views"
    assert explorer.call("start").startswith("fail already running (step 1 of 3 'centre'")
    assert next_event(events) == ["step", 1, 3, "centre"]

    # catch the long move to "swing", freeze the simulator there and pause the explorer through its port
    wait_until(lambda: (s := explorer.ask("status"))["state"] == "moving" and s["step"] == 2, 10,
               interval=0.01, what="the move to step 2")
    assert sim.call("pause") == "ok paused"
    assert explorer.ask("status")["state"] == "moving"  # frozen joints: no reading can reach the target
    command.write(Bottle(values=["pause", "low_score"]))
    wait_until(lambda: explorer.ask("status")["state"] == "paused", 10, what="the explorer paused")
    assert sim.call("resume") == "ok resumed"
    status = explorer.ask("status")
    assert status["cause"] == "low_score" and status["paused_in"] == "moving" and 0 < status["progress"] < 0.5

    # the pose is held where the joints were, short of the swing target: the joints stop changing
    def settled():
        a = pose(joints)
        for _ in range(5):
            joints.read(timeout=2)
        b = pose(joints)
        return b if all(abs(a[j] - b[j]) < 1e-4 for j in SWING) else None
    held = wait_until(settled, 20, what="the joints stop changing")
    assert any(abs(held[j] - v) > math.radians(5) for j, v in SWING.items())  # held mid-move
    for _ in range(30):  # a second of frames: still there
        later = pose(joints)
        assert all(abs(later[j] - held[j]) < 1e-4 for j in SWING)
    assert explorer.ask("status")["state"] == "paused" and events.read(timeout=0.1) is None

    command.write(Bottle(values=["resume"]))
    assert next_event(events) == ["step", 2, 3, "swing"]
    assert next_event(events) == ["step", 3, 3, "up"]
    assert next_event(events) == ["finished", 3]
    status = explorer.ask("status")
    assert status["state"] == "finished" and status["progress"] == 1.0 and len(status["reach_s"]) == 3
    assert status["commands"] == {"pause": 1, "resume": 1, "ignored": 0, "bad": 0}
    end = pose(joints)
    for j, v in UP.items():
        assert end[j] == pytest.approx(v, abs=0.005 if j == "torso_heave" else math.radians(1.5)), j


def test_bad_commands_are_counted_and_stop_holds(rig):
    explorer, events, joints, command, sim = rig
    for values in (["fly"], [], [3, "x"], ["pause", "a", "b"], ["resume", 1]):
        command.write(Bottle(values=values))
    command.write(Bottle(values=["resume"]))  # fits no state: not paused
    wait_until(lambda: explorer.ask("status")["commands"]["ignored"] == 1, 10, what="commands counted")
    assert explorer.ask("status")["commands"]["bad"] == 5
    assert explorer.call("resume").startswith("fail not paused (idle)")
    assert explorer.call("stop now").startswith("fail usage: stop")
    assert explorer.call("fly").startswith("fail unknown command 'fly'")
    assert explorer.call("set trajectory /no/such.toml").startswith("fail trajectory '/no/such.toml'")
    assert explorer.call("start").startswith("ok exploring")
    assert explorer.call('set trajectory ""').startswith("fail the exploration is moving")
    assert next_event(events) == ["step", 1, 3, "centre"]
    assert explorer.call("stop").startswith("ok stopped (holding)")
    before = explorer.ask("status")
    assert before["state"] == "idle"
    wait_until(lambda: explorer.ask("status")["updates"] > before["updates"] + 5, what="explorer keeps running")
    assert explorer.ask("status")["targets_sent"] == before["targets_sent"]  # idle: commands nothing
    assert explorer.call('set trajectory ""') == 'ok trajectory = ""'
    assert explorer.ask("status")["trajectory"] == "sim/exploration.toml"
    assert np.isfinite(list(pose(joints).values())).all()


def test_a_view_is_held_until_the_detector_scored_its_frames(rig, node, tmp_path):
    explorer, events, joints, command, sim = rig
    path = tmp_path / "scored.toml"
    path.write_text(SCORED)
    assert explorer.call(f"set trajectory {path}").startswith("ok")
    scored = node.out_port("/t/scored:o", Detections)
    assert connect(node, "/t/scored:o", "/exploration/scored:i")["ok"]
    wait_until(scored.has_readers, what="the explorer listens to the test's scored port")
    assert explorer.call("start").startswith("ok exploring: 2 steps")
    assert next_event(events) == ["step", 1, 2, "centre"]
    wait_until(lambda: explorer.ask("status")["state"] == "holding", 10, what="the first view held")
    # past the dwell with no frame scored: still held, and the joints are still (nothing was commanded anew)
    wait_until(lambda: explorer.ask("status")["phase_s"] > 1.0, 10, what="a second of holding")
    status = explorer.ask("status")
    assert (status["state"], status["step"], status["scored"]) == ("holding", 1, [0]), status
    # the port keeps the latest message only: each frame is sent once the previous one was counted
    for k in range(1, 5):
        scored.write(Detections(image_seq=k, width=320, height=240))
        wait_until(lambda k=k: explorer.ask("status")["scored"][0] == k or explorer.ask("status")["step"] == 2,
                   10, what=f"scored frame {k} counted")
    assert next_event(events) == ["step", 2, 2, "left"]
    status = explorer.ask("status")
    assert status["scored"][0] == 4 and status["short_holds"] == 0, status
    # the second view gets no frame: it is held max_dwell seconds, then the walk ends, one short hold counted
    assert next_event(events) == ["finished", 2]
    status = explorer.ask("status")
    assert status["state"] == "finished" and status["scored"] == [4, 0] and status["short_holds"] == 1, status
    assert len(status["reach_s"]) == 2 and status["duration_s"] >= 8.0, status  # the second hold lasted max_dwell
