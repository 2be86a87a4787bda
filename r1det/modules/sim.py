"""``r1det module sim``: the MuJoCo R1 on the bus.

Publishes, per rendered frame and with the same ``seq`` and ``stamp`` on every port:
``/r1sim/head/rgbImage:o``, ``/r1sim/head/depthImage:o``, ``/r1sim/torso/rgbImage:o``,
``/r1sim/torso/depthImage:o`` (Image), ``/r1sim/joints:o`` (Joints) and ``/r1sim/gt:o`` (GroundTruth,
one message per camera: for evaluation and the simulated teacher only). Takes joint targets (Joints) on
``/r1sim/head/cmd:i`` (neck_pitch, neck_yaw) and ``/r1sim/torso/cmd:i`` (torso_*), clamped to the
joint limits. Each frame advances simulated time by ``1 / 30`` s; ``rate`` sets how many frames are
produced per wall-clock second (30: real time; 0: as fast as possible).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from r1det.bus import GroundTruth, Image, InPort, Joints, OutPort, parse_reply
from r1det.config import library_config
from r1det.module import Module, ModuleConfig
from r1det.portspec import PortSpec
from r1det.robot import CAMERAS, HEAD_JOINTS, TORSO_JOINTS
from r1det.sim.config import SimConfig


@dataclass(frozen=True)
class SimModuleConfig(ModuleConfig, SimConfig):
    """The module's ports and pacing, and every :class:`SimConfig` setting (width, height, seed, ...)."""

    name: str = "sim"
    period: float = 0.001
    prefix: str = "/r1sim"
    rate: float = 30.0          # frames per wall-clock second; 0 = as fast as possible
    scene: str = ""             # initial scene: "handheld:<object>[:<motion>]" or "table:<group>:<A|B>"
    cameras: tuple[str, ...] = CAMERAS

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.rate < 0:
            raise ValueError("rate must be >= 0 frames per second (0: as fast as possible)")
        if not set(self.cameras) <= set(CAMERAS) or not self.cameras:
            raise ValueError(f"cameras must be a non-empty subset of {', '.join(CAMERAS)}; got {self.cameras}")


def parse_scene(words: list[Any]) -> tuple[str, tuple]:
    """``["handheld", "mug_0", "rotation2d"]`` / ``["table", 3, "B"]`` → (kind, args); raises ValueError."""
    if len(words) >= 2 and words[0] == "handheld" and len(words) <= 4:
        motion = str(words[2]) if len(words) > 2 else "mixed"
        seed = int(words[3]) if len(words) > 3 else 0
        return "handheld", (str(words[1]), motion, seed)
    if len(words) == 3 and words[0] == "table" and str(words[2]) in ("A", "B"):
        try:
            return "table", (int(words[1]), str(words[2]))
        except ValueError:
            pass
    raise ValueError("usage: scene handheld <object> [motion] [seed] | scene table <group> <A|B>")


class SimModule(Module):
    kind = "sim"
    Config = SimModuleConfig
    config: SimModuleConfig
    # the ports of ports(), opened as attributes by the runtime
    joints_out: OutPort
    gt_out: OutPort
    head_cmd: InPort[Joints]
    torso_cmd: InPort[Joints]
    COMMANDS = {
        "scene handheld <object> [motion] [seed]": "a person shows <object> (motion: rotation2d rotation3d "
                                                   "scale translation mixed)",
        "scene table <group> <A|B>": "a test group's objects on the table, arrangement A or B",
        "objects": "list the catalog's objects with split and group",
        "pause": "stop simulating and publishing",
        "resume": "simulate and publish again",
        "reset": "restart the current scene from its first frame",
        "rate <hz>": "frames per second of wall-clock time (0: as fast as possible)",
    }

    @classmethod
    def ports(cls, cfg: SimModuleConfig) -> tuple[PortSpec, ...]:
        p, size = cfg.prefix, f"{cfg.width}×{cfg.height}"
        cams = tuple(spec for cam in cfg.cameras for spec in (
            PortSpec(f"{cam}_rgb_out", f"{p}/{cam}/rgbImage:o", "out", Image, doc=f"{cam} camera, rgb8 {size}"),
            PortSpec(f"{cam}_depth_out", f"{p}/{cam}/depthImage:o", "out", Image,
                     doc=f"{cam} camera, depth32f (m) {size}")))
        return cams + (
            PortSpec("joints_out", f"{p}/joints:o", "out", Joints,
                     doc="torso_heave (m), torso_roll/pitch/yaw, neck_pitch/yaw (rad)"),
            PortSpec("gt_out", f"{p}/gt:o", "out", GroundTruth,
                     doc="visible boxes, one message per camera per frame (evaluation and the simulated teacher only)"),
            PortSpec("head_cmd", f"{p}/head/cmd:i", "in", Joints,
                     doc="neck_pitch, neck_yaw targets, clamped to the limits"),
            PortSpec("torso_cmd", f"{p}/torso/cmd:i", "in", Joints, doc="torso_* targets, clamped to the limits"))

    def configure(self) -> None:
        from r1det.sim import Simulator

        cfg = self.config
        self.sim = Simulator(library_config(SimConfig, cfg))
        self.image_out = {cam: (getattr(self, f"{cam}_rgb_out"), getattr(self, f"{cam}_depth_out"))
                          for cam in cfg.cameras}
        self.rate = cfg.rate
        self.paused = False
        self.frames = 0
        self.rejected_cmds = 0
        self.next_t = time.monotonic()
        self.fps = 0.0
        self._fps_t, self._fps_n = time.monotonic(), 0
        if cfg.scene:
            words = cfg.scene.split(":")
            reply = self._scene(words)
            if not (r := parse_reply(reply)).ok:
                raise ValueError(f"scene {cfg.scene!r}: {r.text}")
        else:
            group0 = self.sim.catalog.groups[0]
            self.sim.scene_handheld(group0[0].name)

    # ------------------------------------------------------------ loop
    def _apply_commands(self) -> None:
        for port, allowed in ((self.head_cmd, HEAD_JOINTS), (self.torso_cmd, TORSO_JOINTS)):
            msg = port.read(timeout=0)
            if msg is None:
                continue
            targets = {n: v for n, v in msg.as_dict().items() if n in allowed}
            if len(targets) != len(msg.names):
                self.rejected_cmds += 1  # names that do not belong to this part are ignored
            if targets:
                self.sim.set_joint_targets(targets)

    def update(self) -> None:
        if self.paused:
            return
        now = time.monotonic()
        if self.rate > 0:
            if now < self.next_t:
                return
            self.next_t = max(self.next_t + 1.0 / self.rate, now - 1.0 / self.rate)
        self._apply_commands()
        self.sim.step()
        frame = self.sim.render(cameras=self.config.cameras)
        self.publish(frame)

    def publish(self, frame) -> None:
        seq, stamp = frame.seq, time.time()
        for cam, (rgb_out, depth_out) in self.image_out.items():
            cf = frame.cameras[cam]
            rgb_out.write(Image.rgb(cf.rgb, seq=seq, stamp=stamp))
            depth_out.write(Image.depth(cf.depth, seq=seq, stamp=stamp))
            self.gt_out.write(GroundTruth(
                seq=seq, stamp=stamp, image_seq=seq, camera=cam,
                boxes=np.asarray([g.box for g in cf.gt], np.float32).reshape(-1, 4),
                labels=[g.label for g in cf.gt], visible_px=np.array([g.visible_px for g in cf.gt], np.int32)))
        names = list(frame.joints)
        self.joints_out.write(Joints(seq=seq, stamp=stamp, names=names,
                                     positions=np.array([frame.joints[n] for n in names], np.float64)))
        self.frames += 1
        self._fps_n += 1
        if time.monotonic() - self._fps_t >= 1.0:
            self.fps = self._fps_n / (time.monotonic() - self._fps_t)
            self._fps_t, self._fps_n = time.monotonic(), 0

    # ------------------------------------------------------------ rpc
    def _scene(self, words: list[Any]) -> str:
        try:
            kind, args = parse_scene(words)
            info = self.sim.scene_handheld(*args) if kind == "handheld" else self.sim.scene_table(*args)
        except KeyError as e:
            return f"fail {e.args[0] if e.args else 'unknown object'}; see 'objects'"
        except ValueError as e:
            return f"fail {e}"
        return f"ok scene {info.kind} {' '.join(info.objects)}" + (f" motion {info.motion}" if info.motion else "")

    def respond(self, words: list[Any]) -> str | None:
        cmd = words[0]
        if cmd == "scene":
            return self._scene(words[1:])
        if cmd in ("objects", "pause", "resume", "reset") and len(words) != 1:
            return f"fail usage: {cmd} (no arguments)"
        if cmd == "objects":
            rows = [f"{o.name} {o.category} {o.split} {'-' if o.group is None else o.group}"
                    for o in self.sim.catalog.instances]
            return "ok " + str(len(rows)) + " objects (name category split group)\n" + "\n".join(rows)
        if cmd == "pause":
            self.paused = True
            return "ok paused"
        if cmd == "resume":
            self.paused = False
            self.next_t = time.monotonic()
            return "ok resumed"
        if cmd == "reset":
            self.sim.reset()
            return "ok reset"
        if cmd == "rate":
            if len(words) != 2 or not isinstance(words[1], (int, float)) or words[1] < 0:
                return "fail usage: rate <hz> (a number >= 0; 0: as fast as possible)"
            self.rate = float(words[1])
            self.next_t = time.monotonic()
            return f"ok rate {self.rate:g}"
        return None

    def status(self) -> dict[str, Any]:
        s = self.sim.scene
        return {"frames": self.frames, "fps": round(self.fps, 1), "rate": self.rate, "paused": self.paused,
                "scene": {"kind": s.kind, "objects": s.objects, "motion": s.motion, "group": s.group,
                          "arrangement": s.arrangement} if s else None,
                "joints": {k: round(v, 4) for k, v in self.sim.joints().items()},
                "rejected_commands": self.rejected_cmds}

    def close(self) -> None:
        self.sim.close()
