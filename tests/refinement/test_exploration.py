"""The explorer's trajectory file and state machine, on a fake clock and a fake robot (no bus, no MuJoCo)."""
from __future__ import annotations

import math

import pytest

from r1det.refinement.exploration import (
    Explorer,
    ExplorerError,
    Trajectory,
    TrajectoryError,
    load_trajectory,
    split_parts,
)
from r1det.robot import JOINT, JOINT_NAMES

D = math.radians


def traj(*steps: dict, **top) -> Trajectory:
    return Trajectory.from_dict({**top, "steps": list(steps)}, "test.toml")


TWO = dict(tolerance_deg=1.0, timeout=2.0)
S1 = {"name": "a", "dwell": 1.0, "joints": {"neck_pitch": 30.0, "torso_yaw": 10.0}}
S2 = {"name": "b", "dwell": 0.5, "joints": {"neck_yaw": -20.0, "torso_heave": 0.1}}


class FakeRobot:
    """Joints that move toward the commanded targets by at most ``speed`` radians per tick (a prismatic
    joint: 0.2 m per radian of ``speed``); joints in ``stuck`` never move."""

    def __init__(self, speed: float = D(5), stuck: tuple[str, ...] = ()) -> None:
        self.q = {j: 0.0 for j in JOINT_NAMES}
        self.ctrl = dict(self.q)
        self.speed, self.stuck = speed, stuck

    def command(self, out) -> None:
        self.ctrl.update(out.head)
        self.ctrl.update(out.torso)

    def tick(self) -> None:
        for j, target in self.ctrl.items():
            if j not in self.stuck:
                step = self.speed * (0.2 if JOINT[j].prismatic else 1.0)
                self.q[j] += max(-step, min(step, target - self.q[j]))


def run(explorer: Explorer, robot: FakeRobot, t: float, until: float, dt: float = 0.05) -> tuple[float, list]:
    """Tick the robot and the explorer from ``t`` to ``until`` seconds; (time reached, events)."""
    events = []
    while t < until - 1e-9:
        out = explorer.on_joints(dict(robot.q), t)
        events += out.events
        robot.command(out)
        robot.tick()
        t += dt
    return t, events


# ---------------------------------------------------------------- the file
def test_the_shipped_trajectory_loads_and_has_distinct_views_within_limits():
    t = load_trajectory()
    assert t.source == "sim/exploration.toml" and len(t.steps) >= 3
    assert t.tolerance == pytest.approx(D(1.5)) and t.tolerance_m == 0.005 and t.timeout == 8.0
    assert 25 <= t.dwell_s <= 40  # about 200 scored frames at 5-8 frames/s, moves on top
    assert t.frames * len(t.steps) >= 150 and t.max_dwell >= max(s.dwell for s in t.steps)
    assert set(t.steps[0].joints) == set(JOINT_NAMES)  # the first view does not depend on where the robot was
    poses, pose = [], {}
    for s in t.steps:
        pose = {**pose, **s.joints}
        for j, v in s.joints.items():
            lo, hi = JOINT[j].limits
            assert lo <= v <= hi, (s.name, j)
        poses.append(tuple(round(pose[j], 4) for j in JOINT_NAMES))
    assert len(set(poses)) == len(poses) >= 3
    assert len({s.name for s in t.steps}) == len(t.steps)


def test_units_defaults_and_a_file_path(tmp_path):
    path = tmp_path / "t.toml"
    path.write_text('[[steps]]\nname = "x"\ndwell = 2\n[steps.joints]\nneck_pitch = 45.0\ntorso_heave = 0.1\n')
    t = load_trajectory(path)
    assert t.source == str(path) and t.timeout == 8.0 and t.tolerance == pytest.approx(D(1.5))
    assert t.steps[0].joints == {"neck_pitch": pytest.approx(D(45)), "torso_heave": 0.1}  # degrees -> rad, m stays
    assert t.joints == ("torso_heave", "neck_pitch")  # the robot's order
    assert t.tolerance_of("torso_heave") == 0.005 and t.tolerance_of("neck_pitch") == pytest.approx(D(1.5))


@pytest.mark.parametrize("data, message", [
    ({"steps": []}, "needs at least one [[steps]]"),
    ({}, "needs at least one [[steps]]"),
    ({"steps": [S1], "tolerence_deg": 1}, "unknown key(s) tolerence_deg"),
    ({"steps": [S1], "timeout": 0}, "timeout must be a positive number"),
    ({"steps": [S1], "tolerance_deg": -1}, "tolerance_deg must be a positive number"),
    ({"steps": [S1], "tolerance_m": True}, "tolerance_m must be a positive number"),
    ({"steps": [S1, {**S2, "dwell": 0}]}, "step 2 'b': dwell (seconds) must be a positive number"),
    ({"steps": [S1, {"name": "b", "joints": {"neck_yaw": 0}}]}, "step 2 'b': dwell (seconds) must be a positive"),
    ({"steps": [{**S1, "joints": {"neck_roll": 3.0}}]}, "step 1 'a': unknown joint 'neck_roll'"),
    ({"steps": [S1, {**S2, "joints": {"neck_pitch": 60.0}}]},
     "step 2 'b': joint neck_pitch = 60 deg is outside its limits [-30, 50] deg"),
    ({"steps": [{**S1, "joints": {"torso_heave": 0.2}}]},
     "step 1 'a': joint torso_heave = 0.2 m is outside its limits [0, 0.17] m"),
    ({"steps": [{**S1, "joints": {"neck_yaw": "left"}}]}, "step 1 'a': joint neck_yaw must be a number (deg)"),
    ({"steps": [{**S1, "joints": {"neck_yaw": math.nan}}]}, "step 1 'a': joint neck_yaw must be a number"),
    ({"steps": [{**S1, "joints": {}}]}, "step 1 'a': needs a [steps.joints] table"),
    ({"steps": [{"dwell": 1, "joints": {"neck_yaw": 0}}]}, "step 1: needs a name"),
    ({"steps": [{**S1, "speed": 2}]}, "step 1 'a': unknown key(s) speed"),
    ({"steps": ["centre"]}, "step 1: expected a table"),
    ({"steps": [S1], "frames": -1}, "frames must be a whole number >= 0, got -1"),
    ({"steps": [S1], "frames": 2.5}, "frames must be a whole number >= 0, got 2.5"),
    ({"steps": [S1], "max_dwell": 0}, "max_dwell must be a positive number"),
    ({"steps": [S1, S2], "max_dwell": 0.8}, "step(s) a: dwell longer than max_dwell 0.8 s"),
])
def test_bad_trajectories_say_where_and_what(data, message):
    with pytest.raises(TrajectoryError) as e:
        Trajectory.from_dict(data, "bad.toml")
    assert str(e.value).startswith("bad.toml: ") and message in str(e.value)


def test_a_file_that_is_not_toml_or_missing(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[[steps]\n")
    with pytest.raises(ValueError):
        load_trajectory(bad)
    with pytest.raises(FileNotFoundError):
        load_trajectory(tmp_path / "none.toml")


# ---------------------------------------------------------------- walking it
def test_steps_are_reached_in_order_then_finished():
    ex, robot = Explorer(traj(S1, S2, **TWO)), FakeRobot()
    assert ex.status(0.0)["state"] == "idle" and ex.status(0.0)["step"] == 0
    ex.start(0.0)
    t, events = run(ex, robot, 0.0, 10.0)
    assert events == [["step", 1, 2, "a"], ["step", 2, 2, "b"], ["finished", 2]]
    st = ex.status(t)
    assert st["state"] == "finished" and st["progress"] == 1.0 and st["step"] == 2 and st["name"] == "b"
    assert len(st["reach_s"]) == 2 and all(r > 0 for r in st["reach_s"])
    # 30 deg at 5 deg per 0.05 s tick: 0.3 s to reach step 1; then 1 s of dwell; step 2 (0.1 m at 0.0175 m
    # per tick) 0.3 s, then 0.5 s
    assert st["duration_s"] == pytest.approx(0.3 + 1.0 + 0.3 + 0.5, abs=0.15)
    # joints a step does not name keep the previous step's target; each on its own part's port
    assert robot.q == pytest.approx({"torso_heave": 0.1, "torso_roll": 0.0, "torso_pitch": 0.0,
                                     "torso_yaw": D(10), "neck_pitch": D(30), "neck_yaw": D(-20)}, abs=D(1))
    assert ex.on_joints(dict(robot.q), t).head == {}  # finished: nothing more is commanded


def test_targets_split_by_part_and_first_step_keeps_unnamed_joints_where_they_are():
    ex, robot = Explorer(traj(S1, S2, **TWO)), FakeRobot()
    robot.q["neck_yaw"] = robot.ctrl["neck_yaw"] = D(7)  # unnamed by step 1: keeps its measured position
    ex.start(0.0)
    out = ex.on_joints(dict(robot.q), 0.0)
    assert out.head == pytest.approx({"neck_pitch": D(30), "neck_yaw": D(7)})
    assert out.torso == pytest.approx({"torso_heave": 0.0, "torso_yaw": D(10)})
    assert split_parts({"neck_yaw": 1.0, "torso_roll": 2.0, "neck_pitch": math.nan}) == ({"neck_yaw": 1.0},
                                                                                        {"torso_roll": 2.0})


def test_progress_rises_from_zero_to_one():
    ex, robot = Explorer(traj(S1, S2, **TWO)), FakeRobot()
    ex.start(0.0)
    seen, t = [], 0.0
    while ex.state != "finished" and t < 10:
        t, _ = run(ex, robot, t, t + 0.05)
        seen.append(ex.status(t)["progress"])
    assert seen[0] == 0.0 and seen[-1] == 1.0 and seen == sorted(seen)
    assert any(0.2 < p < 0.5 for p in seen)  # half-way through step 1's dwell: a quarter done


def scored_run(ex: Explorer, robot: FakeRobot, t: float, until: float, every: int, dt: float = 0.05):
    """:func:`run` with a detector that scores one frame every ``every`` ticks (0: none)."""
    events, k = [], 0
    while t < until - 1e-9 and ex.state != "finished":
        if every and k % every == 0:
            ex.on_scored()
        k += 1
        t, ev = run(ex, robot, t, t + dt, dt)
        events += ev
    return t, events


@pytest.mark.parametrize("every, frames, held_s", [
    (1, 10, 1.0),    # 20 frames/s: 10 frames come within the 1 s dwell, which decides
    (5, 10, 2.5),    # 4 frames/s: the 10 frames decide, 2.5 s
    (0, 10, 3.0),    # no detector: max_dwell ends the hold
])
def test_a_view_is_held_until_its_frames_are_scored_at_most_max_dwell(every, frames, held_s):
    ex, robot = Explorer(traj(S1, **TWO, frames=frames, max_dwell=3.0)), FakeRobot()
    ex.start(0.0)
    t, events = scored_run(ex, robot, 0.0, 20.0, every)
    assert events == [["step", 1, 1, "a"], ["finished", 1]]
    st = ex.status(t)
    assert st["duration_s"] == pytest.approx(0.3 + held_s, abs=0.2)
    assert st["short_holds"] == (1 if every == 0 else 0) and st["frames"] == frames
    assert st["scored"] == [0] if every == 0 else st["scored"][0] >= frames


def test_frames_scored_while_moving_or_paused_do_not_count():
    ex, robot = Explorer(traj(S1, S2, **TWO, frames=5)), FakeRobot(speed=D(1))  # 1.5 s to reach step 1
    ex.start(0.0)
    for _ in range(50):
        ex.on_scored()  # moving: not of this view
    t, _ = run(ex, robot, 0.0, 2.0)
    assert ex.state == "holding" and ex.status(t)["scored"] == [0]
    ex.pause(t, "ask")
    for _ in range(50):
        ex.on_scored()
    ex.resume(t)
    t, _ = run(ex, robot, t, t + 2.0)  # the dwell is over, but no frame was scored while holding
    assert ex.state == "holding" and ex.status(t)["scored"] == [0]
    for _ in range(5):
        ex.on_scored()
    t, events = run(ex, robot, t, t + 0.1)
    assert events == [] and ex.state == "moving" and ex.status(t)["scored"] == [5]  # on to step 2


def test_pause_holds_the_measured_pose_and_resume_continues_the_move():
    ex, robot = Explorer(traj(S1, S2, **TWO)), FakeRobot(speed=D(1))  # 30 deg: 1.5 s to reach step 1
    ex.start(0.0)
    t, _ = run(ex, robot, 0.0, 0.5)
    ex.pause(t, "low_score")
    held = dict(ex.measured)  # the last reading
    assert 0 < held["neck_pitch"] < D(30)  # part of the way
    t, events = run(ex, robot, t, t + 5.0)  # much longer than the timeout: a pause never fails
    assert events == [] and {j: robot.q[j] for j in held} == pytest.approx(held)  # held where it was read
    st = ex.status(t)
    assert st["state"] == "paused" and st["cause"] == "low_score" and st["paused_s"] == pytest.approx(5.0, abs=0.06)
    assert st["targets_deg"]["neck_pitch"] == pytest.approx(math.degrees(held["neck_pitch"]), abs=1e-3)
    ex.pause(t, "again")  # pausing again only updates the cause
    assert ex.status(t)["cause"] == "again"
    ex.resume(t)
    assert ex.state == "moving"
    t, events = run(ex, robot, t, t + 10.0)
    assert events == [["step", 1, 2, "a"], ["step", 2, 2, "b"], ["finished", 2]]


def test_a_pause_while_holding_keeps_the_remaining_dwell():
    ex, robot = Explorer(traj(S1, S2, **TWO)), FakeRobot()
    ex.start(0.0)
    t, events = run(ex, robot, 0.0, 0.4)
    assert events == [["step", 1, 2, "a"]] and ex.state == "holding"
    reached = t - 0.05  # within a tick
    t, _ = run(ex, robot, t, reached + 0.6)
    ex.pause(t, "no_tracks")
    progress = ex.status(t)["progress"]
    t2, events = run(ex, robot, t, t + 3.0)
    assert events == [] and ex.status(t2)["progress"] == progress
    ex.resume(t2)
    t3, _ = run(ex, robot, t2, t2 + 0.3)  # 0.4 s of dwell remain: still there
    assert ex.state == "holding" and ex.status(t3)["step"] == 1
    t4, _ = run(ex, robot, t3, t3 + 0.2)
    assert ex.state == "moving" and ex.status(t4)["step"] == 2


def test_a_step_not_reached_in_time_fails_naming_step_joint_and_error():
    ex, robot = Explorer(traj(S1, S2, **TWO)), FakeRobot(stuck=("neck_yaw",))
    ex.start(0.0)
    t, events = run(ex, robot, 0.0, 5.0)
    assert events[0] == ["step", 1, 2, "a"] and events[1][0] == "failed" and len(events) == 2
    why = events[1][1]
    assert why == ("step 2 'b' not reached within 2 s: neck_yaw at 0 deg, target -20 deg "
                   "(error 20 deg > tolerance 1 deg)")
    st = ex.status(t)
    assert st["state"] == "failed" and st["reason"] == why and st["step"] == 2
    assert ex.update(t).head == {}  # after the failure nothing more is commanded


def test_the_failure_is_followed_by_one_hold_at_the_measured_pose():
    ex, robot = Explorer(traj(S1, **TWO)), FakeRobot(stuck=("torso_yaw",))
    ex.start(0.0)
    t, out = 0.0, None
    while ex.state != "failed":
        out = ex.on_joints(dict(robot.q), t)
        robot.command(out)
        robot.tick()
        t += 0.05
    assert out is not None and out.events[0][0] == "failed" and "torso_yaw" in out.events[0][1]
    assert out.torso["torso_yaw"] == 0.0 and out.head["neck_pitch"] == pytest.approx(D(30))


def test_no_joint_readings_fail_after_the_timeout():
    ex = Explorer(traj(S1, **TWO))
    ex.start(0.0)
    assert ex.update(1.0).events == [] and ex.update(1.0).head == {"neck_pitch": pytest.approx(D(30))}
    assert ex.update(2.5).events == [["failed", "step 1 'a' not reached within 2 s: no joint positions received"]]


def test_incomplete_joint_readings_are_counted_and_not_used():
    ex, robot = Explorer(traj(S1, **TWO)), FakeRobot()
    ex.start(0.0)
    ex.on_joints({"neck_pitch": D(30)}, 0.0)  # no torso_yaw
    assert ex.status(0.0)["incomplete_joints"] == 1 and ex.measured == {}
    ex.on_joints({**robot.q, "extra": 1.0}, 0.1)  # extra joints are fine
    assert ex.status(0.1)["incomplete_joints"] == 1 and set(ex.measured) == {"torso_yaw", "neck_pitch"}


def test_commands_that_do_not_fit_the_state():
    ex, robot = Explorer(traj(S1, **TWO)), FakeRobot()
    with pytest.raises(ExplorerError, match=r"not running \(idle\)"):
        ex.pause(0.0)
    with pytest.raises(ExplorerError, match=r"not paused \(idle\)"):
        ex.resume(0.0)
    ex.start(0.0)
    run(ex, robot, 0.0, 0.1)
    with pytest.raises(ExplorerError, match=r"already running \(step 1 of 1 'a', moving\); stop first"):
        ex.start(0.1)
    with pytest.raises(ExplorerError, match="not paused"):
        ex.resume(0.1)
    measured = dict(ex.measured)
    hold = ex.stop()
    assert ex.state == "idle" and hold == measured and set(hold) == {"torso_yaw", "neck_pitch"}
    assert ex.update(0.2).head == {} and ex.update(0.2).torso == {}  # idle: commands nothing
    ex.start(0.3)  # a new start begins at step 1 again
    _, events = run(ex, robot, 0.3, 3.0)
    assert events == [["step", 1, 1, "a"], ["finished", 1]]
    ex.start(3.0)  # finished: may start again
    assert ex.state == "moving" and ex.status(3.0)["reach_s"] == []
