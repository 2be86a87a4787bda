"""``r1det module explorer``: drives the torso and head through the table-view trajectory.

In: ``/exploration/command:i`` (Bottle ``["pause", <cause>]`` / ``["resume"]``, from the annotation
tracker's ``/AnnotationsPropagator/exploration:o``), ``/exploration/joints:i`` (Joints, connect
``/r1sim/joints:o``), ``/exploration/scored:i`` (Detections, connect ``/detection/dets:o``: a view is held
until the detector has scored the trajectory's ``frames`` frames there). Out: ``/exploration/torso:o``
and ``/exploration/head:o`` (Joints targets of the torso / neck joints the trajectory names, re-sent every
period while running or paused; connect ``/r1sim/torso/cmd:i`` and ``/r1sim/head/cmd:i``),
``/exploration/events:o`` (Bottle ``["step", i, n, name]`` on reaching step i of n, 1-based;
``["finished", n]``; ``["failed", "<why>"]``; read by the manager).

RPC: ``start`` (from step 1), ``pause [cause]``, ``resume``, ``stop`` (idle, the joints stay where they
are), ``status`` (state, step, progress, seconds). When idle, finished or failed it commands nothing, so
the gaze (or anyone) may drive the head. The trajectory, its states and its checks:
:mod:`r1det.refinement.exploration`; the default trajectory: ``sim/exploration.toml``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from r1det.bus import Bottle, Detections, InPort, Joints, OutPort
from r1det.module import Module, ModuleConfig
from r1det.portspec import PortSpec
from r1det.refinement.exploration import Explorer, ExplorerError, Output, load_trajectory, split_parts


@dataclass(frozen=True)
class ExplorerModuleConfig(ModuleConfig):
    """The module's ports and its trajectory file (``""``: the shipped ``sim/exploration.toml``)."""

    name: str = "exploration"
    period: float = 0.05
    command: str = "/exploration/command:i"
    joints: str = "/exploration/joints:i"
    scored: str = "/exploration/scored:i"
    torso: str = "/exploration/torso:o"
    head: str = "/exploration/head:o"
    events: str = "/exploration/events:o"
    trajectory: str = ""


class ExplorerModule(Module):
    kind = "explorer"
    Config = ExplorerModuleConfig
    config: ExplorerModuleConfig
    # the ports of ports(), opened as attributes by the runtime
    command_in: InPort[Bottle]
    joints_in: InPort[Joints]
    scored_in: InPort[Detections]
    torso_out: OutPort
    head_out: OutPort
    events_out: OutPort
    COMMANDS = {
        "start": "walk the trajectory from step 1 (refused while running)",
        "pause [cause]": "hold the pose where the joints are",
        "resume": "continue the paused step",
        "stop": "go idle; the joints stay where they are and nothing more is commanded",
    }
    #: a new trajectory file is read at once (refused while running)
    SETTINGS = ("trajectory",)

    @classmethod
    def ports(cls, cfg: ExplorerModuleConfig) -> tuple[PortSpec, ...]:
        return (PortSpec("command_in", cfg.command, "in", Bottle, strict=True, handler=cls.on_command,
                         doc="`pause <cause>` / `resume` (connect `/AnnotationsPropagator/exploration:o`)"),
                PortSpec("joints_in", cfg.joints, "in", Joints,
                         doc="the robot's state (connect `/r1sim/joints:o`)"),
                PortSpec("scored_in", cfg.scored, "in", Detections, handler=cls.on_scored,
                         doc="each frame the detector scored: a view is held until `frames` of them came "
                             "(connect `/detection/dets:o`)"),
                PortSpec("torso_out", cfg.torso, "out", Joints,
                         doc="torso joint targets (m, rad), re-sent every period while running "
                             "(connect `/r1sim/torso/cmd:i`)"),
                PortSpec("head_out", cfg.head, "out", Joints,
                         doc="neck_pitch, neck_yaw targets (rad), re-sent every period while running "
                             "(connect `/r1sim/head/cmd:i`)"),
                PortSpec("events_out", cfg.events, "out", Bottle, strict=True,
                         doc="`step i n name` on reaching step i of n, `finished n`, `failed <why>` "
                             "(connect `/manager/refine:i`)"))

    def configure(self) -> None:
        self.explorer = Explorer(load_trajectory(self.config.trajectory or None))
        self.commands = {"pause": 0, "resume": 0, "ignored": 0, "bad": 0}
        self.events_sent = 0
        self.targets_sent = 0

    def reconfigure(self, old: ExplorerModuleConfig, new: ExplorerModuleConfig) -> None:
        if self.explorer.running:
            raise ValueError(f"the exploration is {self.explorer.state}: stop it first")
        try:
            self.explorer = Explorer(load_trajectory(new.trajectory or None))
        except OSError as e:
            raise ValueError(f"trajectory {new.trajectory!r}: {e.strerror or e}") from None

    # ------------------------------------------------------------ inputs
    def on_command(self, msg: Bottle) -> None:
        words, now = msg.values, time.monotonic()
        cmd = words[0] if words and isinstance(words[0], str) else None
        try:
            if cmd == "pause" and len(words) <= 2:
                self.explorer.pause(now, str(words[1]) if len(words) > 1 else "")
            elif cmd == "resume" and len(words) == 1:
                self.explorer.resume(now)
            else:
                self.commands["bad"] += 1
                return
        except ExplorerError:
            self.commands["ignored"] += 1  # e.g. a resume while not paused, or a pause while idle
            return
        self.commands[cmd] += 1

    def on_scored(self, msg: Detections) -> None:
        self.explorer.on_scored()

    def update(self) -> None:
        now = time.monotonic()
        msg = self.joints_in.read(timeout=0)
        out = self.explorer.update(now) if msg is None else self.explorer.on_joints(msg.as_dict(), now)
        self._publish(out)

    def _publish(self, out: Output) -> None:
        # targets re-sent every period: the command ports keep only the latest, and a late connection
        # (or a restarted simulator) still gets the current one
        for port, targets in ((self.head_out, out.head), (self.torso_out, out.torso)):
            if targets:
                port.write(Joints(names=list(targets), positions=np.array(list(targets.values()))))
                self.targets_sent += 1
        for values in out.events:
            self.events_out.write(Bottle(values=values))
            self.events_sent += 1

    # ------------------------------------------------------------ rpc
    def respond(self, words: list[Any]) -> str | None:
        cmd = str(words[0])
        if cmd not in ("start", "pause", "resume", "stop"):
            return None
        if len(words) != 1 and not (cmd == "pause" and len(words) == 2):
            return f"fail usage: {'pause [cause]' if cmd == 'pause' else cmd + ' (no arguments)'}"
        now = time.monotonic()
        try:
            if cmd == "start":
                self.explorer.start(now)
                self._publish(self.explorer.update(now))
                n = len(self.explorer.trajectory.steps)
                return f"ok exploring: {n} steps, {self.explorer.trajectory.dwell_s:g} s of views"
            if cmd == "pause":
                self.explorer.pause(now, str(words[1]) if len(words) > 1 else "rpc")
                return "ok paused"
            if cmd == "resume":
                self.explorer.resume(now)
                return "ok resumed"
        except ExplorerError as e:
            return f"fail {e}"
        was = self.explorer.state
        hold = self.explorer.stop()
        if hold and was in ("moving", "holding", "paused"):
            self._publish(Output(*split_parts(hold)))  # once: stay where the joints are
        return f"ok stopped ({was})"

    def status(self) -> dict[str, Any]:
        return {**self.explorer.status(time.monotonic()), "commands": dict(self.commands),
                "events_sent": self.events_sent, "targets_sent": self.targets_sent}
