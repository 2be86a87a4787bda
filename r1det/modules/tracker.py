"""``r1det module tracker``: the annotation tracker (``/AnnotationsPropagator/...``) on the bus.

In: ``/AnnotationsPropagator/image:i`` (Image rgb8: every refinement frame, from
``/detection/refine/image:o``), ``/AnnotationsPropagator/ask:i`` (AnnotationRequest: the selector's
asks, from ``/WSModule/ask:o``), ``/AnnotationsPropagator/reply:i`` (Annotation: a human's answers, from
``/teacher/reply:o`` or the web annotator). Out: ``/AnnotationsPropagator/annotations:o`` (Annotation
to the detector's ``/detection/refine/annotations:i``: the tracker's own answers, ``annotator="tracker"``,
and the humans' answers with the asked frame attached), ``/AnnotationsPropagator/ask:o``
(AnnotationRequest to a human, ``reason`` = the cause), ``/AnnotationsPropagator/exploration:o`` (Bottle
``pause <cause>`` / ``resume`` for the explorer and the manager), ``/AnnotationsPropagator/withdraw:o``
(Bottle ``withdraw <request_id>``: an ask to a human no longer wanted, for the web annotator's pages).

Behaviour and policies: :mod:`r1det.refinement.tracking`. The handlers only queue what arrives; one
worker thread, off the module lock, hands it to the :class:`~r1det.refinement.tracking.AnnotationTracker`
in arrival order (asks and answers first, then one frame: tracking 4-5 objects takes milliseconds to
tens of milliseconds a frame) and publishes what it returns. When the worker falls behind by more
than ``frame_queue`` frames the oldest are dropped (counted). RPC: ``propagate``, ``interrupt``,
``max_time <s>``, ``stop``, ``stats``.
"""
from __future__ import annotations

import json
import threading
from collections import deque
from dataclasses import dataclass
from typing import Any

from r1det.bus import Annotation, AnnotationRequest, Bottle, Image, InPort, OutPort
from r1det.config import library_config
from r1det.module import Module, ModuleConfig
from r1det.portspec import PortSpec
from r1det.refinement.tracking import Actions, AnnotationTracker, TrackerConfig, image_of


@dataclass(frozen=True)
class TrackerModuleConfig(ModuleConfig, TrackerConfig):
    """The module's ports, and every :class:`TrackerConfig` setting (algorithm, max_time, overlap_iou, ...).

    Attributes:
        autostart: propagate from the start (otherwise the manager's ``propagate`` starts it).
        frame_queue: frames waiting for the worker before the oldest is dropped.
    """

    name: str = "AnnotationsPropagator"
    period: float = 0.1
    image: str = "/AnnotationsPropagator/image:i"
    ask: str = "/AnnotationsPropagator/ask:i"
    reply: str = "/AnnotationsPropagator/reply:i"
    annotations: str = "/AnnotationsPropagator/annotations:o"
    ask_out: str = "/AnnotationsPropagator/ask:o"
    exploration: str = "/AnnotationsPropagator/exploration:o"
    withdraw: str = "/AnnotationsPropagator/withdraw:o"
    autostart: bool = False
    frame_queue: int = 32

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.frame_queue < 1:
            raise ValueError(f"frame_queue must be >= 1, got {self.frame_queue}")


class TrackerModule(Module):
    kind = "tracker"
    Config = TrackerModuleConfig
    config: TrackerModuleConfig
    # the ports of ports(), opened as attributes by the runtime
    image_in: InPort[Image]
    ask_in: InPort[AnnotationRequest]
    reply_in: InPort[Annotation]
    annotations_out: OutPort
    ask_out: OutPort
    exploration_out: OutPort
    withdraw_out: OutPort
    COMMANDS = {
        "propagate": "track the refinement frames and answer the selector's asks",
        "interrupt": "withdraw the human ask (and the queued asks), resume the exploration",
        "max_time <s>": "seconds after a human answer beyond which the tracks are too old",
        "stop": "stop: withdraw the human ask, forget the tracks",
        "stats": "asks answered by the tracker, sent to a human (by cause), drops (JSON)",
    }
    SETTINGS = ("max_time", "overlap_iou", "human_timeout", "hold_timeout", "min_box_px", "min_inside",
                "check_unseen", "unseen_score", "unseen_iou", "unseen_asks", "check_drift", "drift_score",
                "drift_iou", "algorithm")

    @classmethod
    def ports(cls, cfg: TrackerModuleConfig) -> tuple[PortSpec, ...]:
        return (
            PortSpec("image_in", cfg.image, "in", Image, strict=True, queue_size=cfg.frame_queue,
                     handler=cls._on_image, doc="rgb8 refinement frames, every one tracked "
                                                "(connect `/detection/refine/image:o`)"),
            PortSpec("ask_in", cfg.ask, "in", AnnotationRequest, strict=True, handler=cls._on_ask,
                     doc="the selector's asks (connect `/WSModule/ask:o`)"),
            PortSpec("reply_in", cfg.reply, "in", Annotation, strict=True, handler=cls._on_reply,
                     doc="a human's answers (connect `/teacher/reply:o` or the web annotator's)"),
            PortSpec("annotations_out", cfg.annotations, "out", Annotation, strict=True,
                     doc="to the detector: the tracker's answers (`annotator=tracker`) and the humans' "
                         "(with the asked frame attached)"),
            PortSpec("ask_out", cfg.ask_out, "out", AnnotationRequest, strict=True,
                     doc="asks for a human, `reason` = no_tracks, track_failed, overlap, too_old, drift or unseen"),
            PortSpec("exploration_out", cfg.exploration, "out", Bottle, strict=True,
                     doc="`pause <cause>` when a human is asked, `resume` when no ask is pending any more"),
            PortSpec("withdraw_out", cfg.withdraw, "out", Bottle, strict=True,
                     doc="`withdraw <request_id>`: an ask to a human no longer wanted (interrupted, stopped, "
                         "timed out; connect `/annotator/withdraw:i`)"),
        )

    def configure(self) -> None:
        from r1det.refinement.cvtrackers import available_algorithms

        if self.config.algorithm not in available_algorithms():
            raise ValueError(f"algorithm {self.config.algorithm!r} is not in this OpenCV build: "
                             f"{', '.join(available_algorithms())}")
        self.tracker = AnnotationTracker(library_config(TrackerConfig, self.config))
        if self.config.autostart:
            self.tracker.propagate()
        self._lib = threading.Lock()  # the tracker: the worker's steps and the RPC commands
        self._frames: deque[Image] = deque()
        self._control: deque[AnnotationRequest | Annotation] = deque()
        self._wake = threading.Event()
        self.wrong_encoding = 0
        self.frames_dropped = 0
        self.published = {"annotations": 0, "asks": 0, "exploration": 0, "withdrawn": 0}
        self.worker(self._step, name="tracker", idle_wait=0.0)

    def reconfigure(self, old: TrackerModuleConfig, new: TrackerModuleConfig) -> None:
        from r1det.refinement.cvtrackers import available_algorithms

        if new.algorithm not in available_algorithms():
            raise ValueError(f"algorithm {new.algorithm!r} is not in this OpenCV build: "
                             f"{', '.join(available_algorithms())}")
        with self._lib:
            self.tracker.config = library_config(TrackerConfig, new)  # a new algorithm: from the next answer

    # ------------------------------------------------------------ ports -> queues (under the module lock)
    def _on_image(self, msg: Image) -> None:
        if image_of(msg) is None:
            self.wrong_encoding += 1
            return
        self._frames.append(msg)
        if len(self._frames) > self.config.frame_queue:
            self._frames.popleft()
            self.frames_dropped += 1
        self._wake.set()

    def _on_ask(self, msg: AnnotationRequest) -> None:
        self._control.append(msg)
        self._wake.set()

    def _on_reply(self, msg: Annotation) -> None:
        self._control.append(msg)
        self._wake.set()

    # ------------------------------------------------------------ the worker (off the module lock)
    def _step(self) -> bool:
        self._wake.wait(0.1)
        self._wake.clear()
        busy = False
        with self._lib:
            while self._control:
                msg = self._control.popleft()
                self._publish(self.tracker.on_ask(msg) if isinstance(msg, AnnotationRequest)
                              else self.tracker.on_reply(msg))
                busy = True
            if self._frames:
                frame = self._frames.popleft()
                self._publish(self.tracker.on_frame(frame.seq, frame.data))
                busy = True
            self._publish(self.tracker.tick())
        if self._frames or self._control:
            self._wake.set()
        return busy

    def _publish(self, actions: Actions) -> None:
        for ann in actions.annotations:
            self.annotations_out.write(ann)
            self.published["annotations"] += 1
        for req in actions.asks:
            self.ask_out.write(req)
            self.published["asks"] += 1
        for values in actions.exploration:
            self.exploration_out.write(Bottle(values=list(values)))
            self.published["exploration"] += 1
        for rid in actions.withdrawn:
            self.withdraw_out.write(Bottle(values=["withdraw", rid]))
            self.published["withdrawn"] += 1

    # ------------------------------------------------------------ rpc
    def respond(self, words: list[Any]) -> str | None:
        cmd = str(words[0])
        if cmd not in ("propagate", "interrupt", "max_time", "stop", "stats"):
            return None
        if cmd == "max_time":
            if len(words) != 2:
                return "fail usage: max_time <s>"
            return self._set(["set", "max_time", words[1]])
        if len(words) != 1:
            return f"fail usage: {cmd} (no arguments)"
        if cmd == "stats":
            with self._lib:
                return "ok " + json.dumps(self.tracker.stats())
        with self._lib:
            pending = self.tracker.pending
            if cmd == "propagate":
                self._publish(self.tracker.propagate())
                return "ok propagating"
            if cmd == "interrupt":
                self._publish(self.tracker.interrupt())
                return "ok nothing pending" if pending is None else f"ok withdrew {pending.ask.request_id}"
            self._publish(self.tracker.stop())
            self._frames.clear()
            return "ok stopped"

    def status(self) -> dict[str, Any]:
        with self._lib:
            stats = self.tracker.stats()
        return {"tracker": stats, "wrong_encoding": self.wrong_encoding, "frames_dropped": self.frames_dropped,
                "frames_queued": len(self._frames), "published": self.published}
