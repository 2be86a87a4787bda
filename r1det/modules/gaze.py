"""``r1det module gaze``: the gaze controller; moves the head to follow the blob or a detection.

In: ``/gaze/blob:i`` (Detections from the blobber), ``/gaze/dets:i`` (Detections from the detector),
``/gaze/joints:i`` (Joints, the robot's state from ``/r1sim/joints:o``: the current head pose).
Out: ``/gaze/cmd:o`` (Joints ``neck_pitch``, ``neck_yaw`` targets in radians; connect it to
``/r1sim/head/cmd:i``). The module never names its upstream: manifests (or tests) make the connections.

Modes (RPC): ``track-blob`` keeps the blob centre near the image centre; ``look <label>`` centres the
most confident detection of ``label``; ``look-around`` runs a slow scripted scan about the home pose;
``home`` goes to the home pose; ``stop`` sends nothing more (another module, e.g. the explorer, may drive
the head). While tracking, ``lost_timeout`` seconds without a target send the head home; tracking
resumes when the target comes back. Geometry and controller: :mod:`r1det.perception.gaze`.

The home pose is ``home = [pitch, yaw]`` (radians) or, when empty, the first head pose read on
``/gaze/joints:i`` (the pose the robot had when the gaze started).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from r1det.boxes import centre
from r1det.bus import Detections, InPort, Joints, OutPort
from r1det.config import library_config
from r1det.module import Module, ModuleConfig
from r1det.perception.gaze import GazeConfig, HeadPose, PoseHistory, pick_box, scan_pose, servo_target
from r1det.portspec import PortSpec

MODES = ("stop", "home", "track-blob", "look", "look-around")
_HISTORY = 120  # head poses kept by frame seq (4 s at 30 fps): enough for the blob/detector latency


@dataclass(frozen=True)
class GazeModuleConfig(ModuleConfig, GazeConfig):
    """The module's ports and modes, and every :class:`GazeConfig` setting (camera, controller gains)."""

    name: str = "gaze"
    period: float = 0.05
    blob: str = "/gaze/blob:i"
    dets: str = "/gaze/dets:i"
    joints: str = "/gaze/joints:i"
    cmd: str = "/gaze/cmd:o"
    mode: str = "stop"                       # mode at start-up (not "look": it needs a label)
    home: tuple[float, ...] = ()             # (pitch, yaw) radians; empty: first pose read
    lost_timeout: float = 5.0                # seconds without a target before going home
    scan_period: float = 16.0                # look-around period, seconds
    scan_yaw_deg: float = 40.0               # look-around yaw amplitude, degrees
    scan_pitch_deg: float = 8.0              # look-around pitch amplitude, degrees

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.mode not in MODES or self.mode == "look":
            raise ValueError(f"mode must be one of stop, home, track-blob, look-around; got {self.mode!r}")
        if len(self.home) not in (0, 2):
            raise ValueError(f"home must be [] or [pitch, yaw] in radians, got {self.home}")
        if self.lost_timeout <= 0 or self.scan_period <= 0:
            raise ValueError("lost_timeout and scan_period must be positive seconds")


class GazeModule(Module):
    kind = "gaze"
    Config = GazeModuleConfig
    config: GazeModuleConfig
    # the ports of ports(), opened as attributes by the runtime
    blob_in: InPort[Detections]
    dets_in: InPort[Detections]
    joints_in: InPort[Joints]
    cmd_out: OutPort
    COMMANDS = {
        "track-blob": "keep the closest blob (the hand-held object) at the image centre",
        "look <label>": "centre the most confident detection of <label>",
        "look-around": "slow scripted scan about the home pose",
        "home": "go to the home pose",
        "stop": "stop commanding the head",
    }
    #: the controller's gains and the look-around scan (the camera and the limits need a restart)
    SETTINGS = ("gain", "dead_band_deg", "max_step_deg", "lost_timeout", "scan_period", "scan_yaw_deg",
                "scan_pitch_deg")

    @classmethod
    def ports(cls, cfg: GazeModuleConfig) -> tuple[PortSpec, ...]:
        return (PortSpec("blob_in", cfg.blob, "in", Detections,
                         doc="the blobber's box (connect `/blobExtractor/roi:o`)"),
                PortSpec("dets_in", cfg.dets, "in", Detections,
                         doc="the detector's output (connect `/detection/dets:o`)"),
                PortSpec("joints_in", cfg.joints, "in", Joints, handler=cls.on_joints,
                         doc="the robot's state (connect `/r1sim/joints:o`): the head pose of each frame"),
                PortSpec("cmd_out", cfg.cmd, "out", Joints,
                         doc="neck_pitch, neck_yaw targets (rad), re-sent every period (connect `/r1sim/head/cmd:i`)"))

    def configure(self) -> None:
        cfg = self.config
        self.gaze_cfg = library_config(GazeConfig, cfg)
        self.home = HeadPose(*cfg.home) if cfg.home else None
        self.poses = PoseHistory(("blob", "dets"), _HISTORY)
        self.pose: HeadPose | None = None
        self.target: HeadPose | None = None
        self.label: str | None = None
        self.lost = False
        self.commands_sent = 0
        self.servo_steps = 0
        self.set_mode(cfg.mode)

    def reconfigure(self, old: GazeModuleConfig, new: GazeModuleConfig) -> None:
        self.gaze_cfg = library_config(GazeConfig, new)

    # ------------------------------------------------------------ inputs
    def on_joints(self, msg: Joints) -> None:
        pose = HeadPose.from_joints(msg.as_dict())
        if pose is None:
            return
        self.pose = pose
        self.poses.add(msg.seq, pose)

    # ------------------------------------------------------------ modes
    def set_mode(self, mode: str, label: str | None = None) -> None:
        self.mode, self.label = mode, label
        self.mode_t0 = self.last_seen = time.monotonic()
        self.lost = False
        self.target = self.home if mode == "home" else None
        for port in (self.blob_in, self.dets_in):  # old boxes belong to the previous mode
            port.read(timeout=0)

    def _servo(self, msg: Detections | None, source: str, label: str | None) -> None:
        now = time.monotonic()
        i = None if msg is None else pick_box(msg.boxes, msg.scores, msg.labels, label)
        if msg is not None and i is not None:
            pose = self.poses.pose_of(source, msg.image_seq)  # the pose of the box's frame
            if pose is not None:
                self.last_seen, self.lost = now, False
                u, v = centre(msg.boxes[i])
                step = servo_target(u, v, pose, self.gaze_cfg.for_image(msg.size))
                self.servo_steps += 1
                if step is not None:
                    self.target = step
                elif self.target is None:
                    self.target = pose  # centred already: hold this pose
            return
        if now - self.last_seen > self.config.lost_timeout and not self.lost:
            self.lost = True  # nothing to follow: wait at home for the target to come back
            self.target = self.home

    def update(self) -> None:
        if self.home is None and self.pose is not None:
            self.home = self.pose
            if self.mode == "home" or (self.lost and self.target is None):
                self.target = self.home
        if self.mode == "track-blob":
            self._servo(self.blob_in.read(timeout=0), "blob", None)
        elif self.mode == "look":
            self._servo(self.dets_in.read(timeout=0), "dets", self.label)
        elif self.mode == "look-around" and self.home is not None:
            self.target = scan_pose(time.monotonic() - self.mode_t0, self.home, self.gaze_cfg,
                                    self.config.scan_yaw_deg, self.config.scan_pitch_deg, self.config.scan_period)
        if self.mode != "stop" and self.target is not None:
            # re-sent every period: the head port keeps only the latest target, and a late
            # connection (or a restarted simulator) still gets the current one
            cmd = self.target.as_joints()
            self.cmd_out.write(Joints(names=list(cmd), positions=np.array(list(cmd.values()))))
            self.commands_sent += 1

    # ------------------------------------------------------------ rpc
    def respond(self, words: list[Any]) -> str | None:
        cmd = str(words[0])
        if cmd not in ("track-blob", "look", "look-around", "home", "stop"):
            return None
        if cmd == "look":
            if len(words) != 2 or not isinstance(words[1], str):
                return "fail usage: look <label> (one word: a class the detector knows)"
            self.set_mode("look", str(words[1]))
            return f"ok looking at {self.label}"
        if len(words) != 1:
            return f"fail usage: {cmd} (no arguments)"
        if cmd == "home" and self.home is None:
            self.set_mode("home")
            return "ok going home as soon as the head pose is known (nothing on /gaze/joints:i yet)"
        self.set_mode(cmd)
        return {"track-blob": "ok tracking the blob", "look-around": "ok looking around",
                "home": "ok going home", "stop": "ok stopped"}[cmd]

    def status(self) -> dict[str, Any]:
        def deg(p: HeadPose | None):
            return None if p is None else {"pitch": p.pitch, "yaw": p.yaw,
                                           "pitch_deg": round(math.degrees(p.pitch), 2),
                                           "yaw_deg": round(math.degrees(p.yaw), 2)}
        return {"mode": self.mode, "label": self.label, "lost": self.lost, "pose": deg(self.pose),
                "target": deg(self.target), "home": deg(self.home), "commands_sent": self.commands_sent,
                "servo_steps": self.servo_steps, "poses": self.poses.stats()}
