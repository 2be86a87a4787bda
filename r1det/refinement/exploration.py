"""The explorer's table-view trajectory, without the bus: the paper's "exploration module".

Why over 400 lines: the trajectory's file format, its validation and the walker that reads it change together.

A :class:`Trajectory` is a list of :class:`Step` poses of the torso and head (read from
``sim/exploration.toml`` by :func:`load_trajectory`, or from any file in the same format). An
:class:`Explorer` walks it: it commands a step's joint targets, waits until the measured joints are within
the tolerance of them (``moving``), holds the pose for the step's ``dwell`` seconds (``holding``: the frames
the detector scores there) and until the detector has scored the trajectory's ``frames`` frames there
(:meth:`Explorer.on_scored`; at most ``max_dwell`` seconds), then goes on to the next step; after the
last one it is ``finished``. Waiting for the frames makes each view give the same data however busy the
machine is: a detector that scores fewer frames a second gets a longer look. A step
not reached within ``timeout`` seconds makes it ``failed``, with a reason naming the step, the joint and
its error. ``pause`` holds the pose where the joints are (the tracker pauses while a human annotates);
``resume`` continues the step (a moving step's timeout restarts, a holding step's remaining dwell goes on).

The object does no I/O and reads no clock: every call takes ``now`` (seconds, any monotonic clock) and
the joints the robot measured; :meth:`Explorer.update` and :meth:`Explorer.on_joints` return the targets
to command and the events to announce (:class:`Output`). The module :mod:`r1det.modules.explorer` wires
it to the bus.

Units: inside, metres for ``torso_heave`` and radians for the revolute joints (as on the bus); the file
writes degrees for revolute joints and metres for ``torso_heave``.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from r1det.resources import load_toml
from r1det.robot import JOINT, JOINT_NAMES

#: The explorer's states (``status()["state"]``).
STATES = ("idle", "moving", "holding", "paused", "finished", "failed")
_TOP_KEYS = {"tolerance_deg", "tolerance_m", "timeout", "frames", "max_dwell", "steps"}
_STEP_KEYS = {"name", "dwell", "joints"}


class TrajectoryError(ValueError):
    """A trajectory file that cannot be walked (unknown joint, target outside the limits, bad number)."""


class ExplorerError(ValueError):
    """A command that does not fit the explorer's state (``start`` while running, ``resume`` when not paused)."""


@dataclass(frozen=True)
class Step:
    """One pose of the trajectory.

    Attributes:
        name: what the view is ("centre", "left", ...), announced in the ``step`` event.
        joints: joint name -> target in metres (``torso_heave``) or radians; joints not named keep the
            target they had (the previous step's, or the position measured at ``start``).
        dwell: seconds the pose is held once reached.
    """

    name: str
    joints: Mapping[str, float]
    dwell: float


@dataclass(frozen=True)
class Trajectory:
    """The checked content of a trajectory file.

    Attributes:
        steps: the poses, in order (at least one).
        tolerance: a revolute joint has reached its target within this many radians.
        tolerance_m: a prismatic joint (``torso_heave``) has reached its target within this many metres.
        timeout: seconds to reach a step before the exploration fails.
        frames: scored frames (:meth:`Explorer.on_scored`) a step's hold also waits for, once its dwell
            is over; 0: the dwell alone.
        max_dwell: seconds a hold lasts at most, however few frames were scored (e.g. no detector).
        source: where it was read from (for error messages and status).
    """

    steps: tuple[Step, ...]
    tolerance: float = math.radians(1.5)
    tolerance_m: float = 0.005
    timeout: float = 8.0
    frames: int = 0
    max_dwell: float = 60.0
    source: str = ""

    @property
    def joints(self) -> tuple[str, ...]:
        """The joints some step names, in the robot's order: the ones the explorer commands and needs."""
        named = {j for s in self.steps for j in s.joints}
        return tuple(j for j in JOINT_NAMES if j in named)

    @property
    def dwell_s(self) -> float:
        """Seconds of holding over the whole trajectory (the moves come on top)."""
        return sum(s.dwell for s in self.steps)

    def tolerance_of(self, joint: str) -> float:
        """The tolerance of ``joint`` in its own unit (metres or radians)."""
        return self.tolerance_m if JOINT[joint].prismatic else self.tolerance

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "") -> Trajectory:
        """Check a parsed file (see ``sim/exploration.toml`` for the format).

        Raises:
            TrajectoryError: naming the file, and the step and joint at fault.
        """
        where = source or "trajectory"

        def fail(msg: str) -> TrajectoryError:
            return TrajectoryError(f"{where}: {msg}")

        unknown = set(data) - _TOP_KEYS
        if unknown:
            raise fail(f"unknown key(s) {', '.join(sorted(unknown))}; expected {', '.join(sorted(_TOP_KEYS))}")
        tol_deg = _positive(data.get("tolerance_deg", 1.5), "tolerance_deg", fail)
        tol_m = _positive(data.get("tolerance_m", 0.005), "tolerance_m", fail)
        timeout = _positive(data.get("timeout", 8.0), "timeout", fail)
        frames = data.get("frames", 0)
        if isinstance(frames, bool) or not isinstance(frames, int) or frames < 0:
            raise fail(f"frames must be a whole number >= 0, got {frames!r}")
        max_dwell = _positive(data.get("max_dwell", 60.0), "max_dwell", fail)
        raw = data.get("steps")
        if not isinstance(raw, list) or not raw:
            raise fail("needs at least one [[steps]] table")
        steps = tuple(_step(i, s, fail) for i, s in enumerate(raw, 1))
        too_long = [s.name for s in steps if s.dwell > max_dwell]
        if too_long:
            raise fail(f"step(s) {', '.join(too_long)}: dwell longer than max_dwell {max_dwell:g} s")
        return cls(steps, math.radians(tol_deg), tol_m, timeout, frames, max_dwell, source)


def _positive(value: Any, what: str, fail) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise fail(f"{what} must be a positive number, got {value!r}")
    return float(value)


def _step(i: int, raw: Any, fail) -> Step:
    if not isinstance(raw, dict):
        raise fail(f"step {i}: expected a table, got {raw!r}")
    name = raw.get("name")
    label = f"step {i}" + (f" {name!r}" if isinstance(name, str) else "")
    if not isinstance(name, str) or not name.strip():
        raise fail(f"{label}: needs a name (a non-empty string)")
    unknown = set(raw) - _STEP_KEYS
    if unknown:
        raise fail(f"{label}: unknown key(s) {', '.join(sorted(unknown))}; expected {', '.join(sorted(_STEP_KEYS))}")
    dwell = _positive(raw.get("dwell"), f"{label}: dwell (seconds)", fail)
    joints = raw.get("joints")
    if not isinstance(joints, dict) or not joints:
        raise fail(f"{label}: needs a [steps.joints] table naming at least one joint")
    out: dict[str, float] = {}
    for jname, value in joints.items():
        joint = JOINT.get(jname)
        if joint is None:
            raise fail(f"{label}: unknown joint {jname!r}; expected one of {', '.join(JOINT_NAMES)}")
        unit = "m" if joint.prismatic else "deg"
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise fail(f"{label}: joint {jname} must be a number ({unit}), got {value!r}")
        lo, hi = joint.range
        if not lo <= value <= hi:
            raise fail(f"{label}: joint {jname} = {value:g} {unit} is outside its limits [{lo:g}, {hi:g}] {unit}")
        out[jname] = float(value) if joint.prismatic else math.radians(value)
    return Step(name.strip(), out, dwell)


def load_trajectory(path: str | Path | None = None) -> Trajectory:
    """The trajectory in ``path``, or the shipped ``sim/exploration.toml`` when ``path`` is None or "".

    Raises:
        TrajectoryError: a file that does not check; FileNotFoundError; r1det.files.FileError (a ValueError naming
            the file: not UTF-8 TOML).
    """
    source = str(path) if path else "sim/exploration.toml"
    return Trajectory.from_dict(load_toml(path or None, "sim", "exploration.toml"), source)


@dataclass
class Output:
    """What one explorer call asks the caller to do.

    Attributes:
        head: neck joint targets to command now (radians); empty: command nothing.
        torso: torso joint targets to command now (metres / radians); empty: command nothing.
        events: Bottle values to announce, in order: ``["step", i, n, name]`` (step i of n reached, 1-based),
            ``["finished", n]``, ``["failed", "<why>"]``.
    """

    head: dict[str, float] = field(default_factory=dict)
    torso: dict[str, float] = field(default_factory=dict)
    events: list[list[Any]] = field(default_factory=list)


def split_parts(targets: Mapping[str, float]) -> tuple[dict[str, float], dict[str, float]]:
    """(head targets, torso targets) of ``targets``, by each joint's command port; unknown (NaN) ones left out."""
    known = {j: v for j, v in targets.items() if not math.isnan(v)}
    head = {j: v for j, v in known.items() if JOINT[j].part == "head"}
    torso = {j: v for j, v in known.items() if JOINT[j].part == "torso"}
    return head, torso


class Explorer:
    """Walks a :class:`Trajectory` (see the module docstring for the states).

    Args:
        trajectory: the poses; default the shipped one (:func:`load_trajectory`).
    """

    def __init__(self, trajectory: Trajectory | None = None) -> None:
        self.trajectory = trajectory if trajectory is not None else load_trajectory()
        self.state = "idle"
        self.index = 0                       # 0-based step; meaningful while running and after
        self.targets: dict[str, float] = {}  # the current step's targets (all trajectory joints)
        self.hold: dict[str, float] = {}     # the pose held while paused
        self.measured: dict[str, float] = {}
        self.reason = ""                     # why it failed
        self.cause = ""                      # why it is paused
        self.reach_s: list[float] = []       # seconds each reached step took to reach
        self.duration_s: float | None = None  # start to finished (or failed), pauses included
        self.incomplete = 0                  # joint readings that lacked a needed joint
        self.scored: list[int] = []          # frames scored while holding each step reached so far
        self.short = 0                       # holds ended by max_dwell before `frames` frames were scored
        self._resume_state = ""
        self._t_start = self._t_phase = self._t_pause = 0.0
        self._dwell_left = 0.0
        self._paused_s = 0.0
        self._pending: list[list[Any]] = []

    # ------------------------------------------------------------ commands
    @property
    def running(self) -> bool:
        return self.state in ("moving", "holding", "paused")

    def start(self, now: float) -> None:
        """Begin at step 1. Raises ExplorerError while running (``stop`` first)."""
        if self.running:
            raise ExplorerError(f"already running ({self._where()}); stop first")
        self.index, self.targets, self.reach_s, self.duration_s = 0, {}, [], None
        self.scored, self.short = [], 0
        self.reason = self.cause = ""
        self._t_start, self._paused_s = now, 0.0
        self._enter_step(now)

    def pause(self, now: float, cause: str = "") -> None:
        """Hold the pose the joints have now until :meth:`resume`. Raises ExplorerError when not running."""
        if not self.running:
            raise ExplorerError(f"not running ({self.state})")
        self.cause = cause
        if self.state == "paused":
            return
        if self.state == "holding":
            self._dwell_left = max(0.0, self.trajectory.steps[self.index].dwell - (now - self._t_phase))
        self._resume_state, self.state, self._t_pause = self.state, "paused", now
        # the position actuators keep going to their last target: command where the joints are instead
        self.hold = {j: self.measured.get(j, self.targets.get(j, 0.0)) for j in self.targets}

    def resume(self, now: float) -> None:
        """Continue the paused step: a move gets its full timeout again, a hold its remaining dwell.
        Raises ExplorerError when not paused."""
        if self.state != "paused":
            raise ExplorerError(f"not paused ({self.state})")
        self._paused_s += now - self._t_pause
        self.state, self.cause, self.hold = self._resume_state, "", {}
        if self.state == "holding":  # the rest of the dwell, from now
            self._t_phase = now - (self.trajectory.steps[self.index].dwell - self._dwell_left)
        else:
            self._t_phase = now

    def stop(self) -> dict[str, float]:
        """Go idle. Returns the pose to command once so the joints stay where they are (the measured
        position of every trajectory joint known; empty when none is known)."""
        self.state, self.cause, self.hold = "idle", "", {}
        return {j: self.measured[j] for j in self.trajectory.joints if j in self.measured}

    # ------------------------------------------------------------ time and joints
    def on_joints(self, positions: Mapping[str, float], now: float) -> Output:
        """A reading of the robot's joints (metres / radians; extra joints ignored), then :meth:`update`.
        A reading without every joint the trajectory names is counted in ``incomplete`` and not used."""
        if all(j in positions for j in self.trajectory.joints):
            self.measured = {j: float(positions[j]) for j in self.trajectory.joints}
        else:
            self.incomplete += 1
        return self.update(now)

    def on_scored(self) -> None:
        """The detector scored a frame: counted for the step being held (frames while moving or paused are not)."""
        if self.state == "holding":
            self.scored[-1] += 1

    def _hold_done(self, now: float) -> bool:
        held, traj = now - self._t_phase, self.trajectory
        if held < traj.steps[self.index].dwell:
            return False
        if self.scored[-1] >= traj.frames:
            return True
        if held >= traj.max_dwell:
            self.short += 1
            return True
        return False

    def update(self, now: float) -> Output:
        """Advance by the clock and the last joint reading; the targets to command and the new events."""
        if self.state == "moving":
            self._check_reached(now)
        if self.state == "holding" and self._hold_done(now):
            self.index += 1
            if self.index < len(self.trajectory.steps):
                self._enter_step(now)
                self._check_reached(now)
            else:
                self.index = len(self.trajectory.steps) - 1
                self.state, self.duration_s = "finished", now - self._t_start
                self._pending.append(["finished", len(self.trajectory.steps)])
        events, self._pending = self._pending, []
        if self.state in ("moving", "holding"):
            return Output(*split_parts(self.targets), events=events)
        if self.state == "paused":
            return Output(*split_parts(self.hold), events=events)
        if self.state == "failed" and events:  # once: stay where the joints got to
            return Output(*split_parts(self.measured), events=events)
        return Output(events=events)

    def _enter_step(self, now: float) -> None:
        step = self.trajectory.steps[self.index]
        base = self.targets or self.measured
        self.targets = {j: step.joints.get(j, base.get(j, math.nan)) for j in self.trajectory.joints}
        self.state, self._t_phase = "moving", now

    def _check_reached(self, now: float) -> None:
        step, traj = self.trajectory.steps[self.index], self.trajectory
        if self.measured:
            # a joint the first step does not name keeps the position measured at start
            self.targets = {j: (self.measured[j] if math.isnan(v) else v) for j, v in self.targets.items()}
            errors = {j: abs(self.measured[j] - v) for j, v in self.targets.items()}
            if all(e <= traj.tolerance_of(j) for j, e in errors.items()):
                self.reach_s.append(now - self._t_phase)
                self.scored.append(0)
                self.state, self._t_phase = "holding", now
                self._pending.append(["step", self.index + 1, len(traj.steps), step.name])
                return
        if now - self._t_phase > traj.timeout:
            self.state, self.duration_s = "failed", now - self._t_start
            self.reason = self._timeout_reason()
            self._pending.append(["failed", self.reason])

    def _timeout_reason(self) -> str:
        step, traj = self.trajectory.steps[self.index], self.trajectory
        head = f"step {self.index + 1} {step.name!r} not reached within {traj.timeout:g} s"
        if not self.measured:
            return f"{head}: no joint positions received"

        def scaled(j: str, v: float) -> float:  # in the unit of the file
            return v if JOINT[j].prismatic else math.degrees(v)
        worst = max(self.targets, key=lambda j: abs(self.measured[j] - self.targets[j]) / traj.tolerance_of(j))
        unit = "m" if JOINT[worst].prismatic else "deg"
        m, t = scaled(worst, self.measured[worst]), scaled(worst, self.targets[worst])
        return (f"{head}: {worst} at {m:.3g} {unit}, target {t:.3g} {unit} "
                f"(error {abs(m - t):.3g} {unit} > tolerance {scaled(worst, traj.tolerance_of(worst)):.3g} {unit})")

    # ------------------------------------------------------------ status
    def _where(self) -> str:
        step = self.trajectory.steps[self.index]
        return f"step {self.index + 1} of {len(self.trajectory.steps)} {step.name!r}, {self.state}"

    def progress(self, now: float) -> float:
        """Fraction of the trajectory done: reached steps' dwells count, a move counts nothing."""
        n = len(self.trajectory.steps)
        if self.state == "finished":
            return 1.0
        if self.state == "idle" and not self.reach_s:
            return 0.0
        done = float(len(self.reach_s))
        state = self._resume_state if self.state == "paused" else self.state
        if state == "holding":
            dwell = self.trajectory.steps[self.index].dwell
            held = dwell - self._dwell_left if self.state == "paused" else min(dwell, now - self._t_phase)
            done += held / dwell - 1.0
        return max(0.0, min(1.0, done / n))

    def status(self, now: float) -> dict[str, Any]:
        """State, step (1-based, 0 before any start), its name, progress (0..1) and seconds."""
        started = self.state != "idle" or bool(self.reach_s)
        step = self.trajectory.steps[self.index]
        paused_now = now - self._t_pause if self.state == "paused" else 0.0

        def deg(pose: Mapping[str, float]) -> dict[str, float]:
            return {j: round(v if JOINT[j].prismatic else math.degrees(v), 3) for j, v in pose.items()
                    if not math.isnan(v)}
        return {
            "state": self.state,
            "step": self.index + 1 if started else 0,
            "steps": len(self.trajectory.steps),
            "name": step.name if started else "",
            "progress": round(self.progress(now), 4),
            "elapsed_s": round(now - self._t_start, 3) if self.running else None,
            "duration_s": None if self.duration_s is None else round(self.duration_s, 3),
            "paused_s": round(self._paused_s + paused_now, 3),
            "phase_s": round(now - self._t_phase, 3) if self.state in ("moving", "holding") else None,
            "reach_s": [round(t, 3) for t in self.reach_s],
            "cause": self.cause,
            "paused_in": self._resume_state if self.state == "paused" else "",
            "reason": self.reason,
            "targets_deg": deg(self.hold if self.state == "paused" else self.targets),
            "measured_deg": deg(self.measured),
            "incomplete_joints": self.incomplete,
            "scored": list(self.scored),
            "frames": self.trajectory.frames,
            "short_holds": self.short,
            "trajectory": self.trajectory.source,
            "dwell_s": self.trajectory.dwell_s,
        }
