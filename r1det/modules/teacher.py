"""``r1det module teacher``: the simulated human, answering annotation requests from the simulator's ground truth.

In: ``/teacher/ask:i`` (AnnotationRequest, connect ``/AnnotationsPropagator/ask:o``) and ``/teacher/gt:i``
(GroundTruth, connect ``/r1sim/gt:o``; the head camera's is kept, by frame seq). Out: ``/teacher/reply:o``
(Annotation, ``annotator`` teacher, the request's ``request_id`` and frame; connect to
``/AnnotationsPropagator/reply:i``). With the evaluation, the only process that reads ground truth.
``set noise <px>`` jitters the boxes; ``miss_prob``, ``wrong_label_prob`` and ``delay`` add the other
kinds of noise (all off by default). Answers are sent from the port handler when due at once, else from
``update`` (every ``period``): nothing sleeps. The drawing and its counts: :mod:`r1det.refinement.teacher`.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from r1det.bus import Annotation, AnnotationRequest, GroundTruth, InPort, OutPort
from r1det.config import library_config
from r1det.module import Module, ModuleConfig
from r1det.portspec import PortSpec
from r1det.refinement.teacher import Teacher, TeacherConfig


@dataclass(frozen=True)
class TeacherModuleConfig(ModuleConfig, TeacherConfig):
    """The module's ports, and every :class:`TeacherConfig` setting (what is drawn, the noise)."""

    name: str = "teacher"
    period: float = 0.02
    ask: str = "/teacher/ask:i"
    gt: str = "/teacher/gt:i"
    reply: str = "/teacher/reply:o"


class TeacherModule(Module):
    kind = "teacher"
    Config = TeacherModuleConfig
    config: TeacherModuleConfig
    # the ports of ports(), opened as attributes by the runtime
    ask_in: InPort[AnnotationRequest]
    gt_in: InPort[GroundTruth]
    reply_out: OutPort
    COMMANDS = {"stats": "requests, images annotated, boxes drawn, noise by kind, dropped by reason (JSON)"}
    SETTINGS = ("noise", "miss_prob", "wrong_label_prob", "delay", "min_visible_px", "labels", "truth_wait")

    @classmethod
    def ports(cls, cfg: TeacherModuleConfig) -> tuple[PortSpec, ...]:
        return (PortSpec("ask_in", cfg.ask, "in", AnnotationRequest, strict=True, handler=cls.on_ask,
                         doc="requests to annotate a frame (connect `/AnnotationsPropagator/ask:o`)"),
                PortSpec("gt_in", cfg.gt, "in", GroundTruth, strict=True, queue_size=2048, handler=cls.on_gt,
                         doc="the simulator's true boxes per frame (connect `/r1sim/gt:o`); head camera kept"),
                PortSpec("reply_out", cfg.reply, "out", Annotation, strict=True,
                         doc="the answers: true boxes and names of the frame, `annotator` teacher "
                             "(connect to `/AnnotationsPropagator/reply:i`)"))

    def configure(self) -> None:
        self.teacher = Teacher(library_config(TeacherConfig, self.config))

    def reconfigure(self, old: TeacherModuleConfig, new: TeacherModuleConfig) -> None:
        self.teacher.set_config(library_config(TeacherConfig, new))

    def on_ask(self, msg: AnnotationRequest) -> None:
        self.teacher.ask(msg)
        self._send()

    def on_gt(self, msg: GroundTruth) -> None:
        self.teacher.add_truth(msg)
        if self.teacher.pending:
            self._send()

    def update(self) -> None:
        if self.teacher.pending:
            self._send()

    def _send(self) -> None:
        for ann in self.teacher.poll():
            self.reply_out.write(ann)

    def respond(self, words: list[Any]) -> str | None:
        if str(words[0]) != "stats":
            return None
        if len(words) != 1:
            return "fail usage: stats (no arguments)"
        return "ok " + json.dumps(self.teacher.stats())

    def status(self) -> dict[str, Any]:
        return self.teacher.stats()
