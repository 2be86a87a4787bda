"""``r1det module selector``: the weakly-supervised module (``/WSModule/...``): self-label, ask, or skip each frame.

In: ``/WSModule/image:i`` (Image rgb8, connect ``/detection/refine/image:o``) and
``/WSModule/predictions:i`` (Detections, connect ``/detection/refine/predictions:o``), paired by the
frame's seq. Out: ``/WSModule/annotations:o`` (self-labels, ``Annotation(annotator="self")``, to
``/detection/refine/annotations:i``) and ``/WSModule/ask:o`` (``AnnotationRequest`` with the frame and the
predicted boxes, to ``/AnnotationsPropagator/ask:i``). Frames are decided only between ``refine`` and
``stop``. The policy and its counts: :mod:`r1det.refinement.selection`. DESIGN's ``/WSModule/reply:i`` is
left out: answers go from the tracker straight to the detector (``docs/selector.md``).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from r1det.bus import Annotation, AnnotationRequest, Detections, Image, InPort, OutPort
from r1det.config import library_config
from r1det.module import Module, ModuleConfig
from r1det.portspec import PortSpec
from r1det.refinement.selection import Selection, Selector, SelectorConfig


@dataclass(frozen=True)
class SelectorModuleConfig(ModuleConfig, SelectorConfig):
    """The module's ports and the pairing capacity, and the thresholds of :class:`SelectorConfig`."""

    name: str = "WSModule"
    image: str = "/WSModule/image:i"
    predictions: str = "/WSModule/predictions:i"
    annotations: str = "/WSModule/annotations:o"
    ask: str = "/WSModule/ask:o"
    capacity: int = 30  # frames waiting for their partner, per stream

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.capacity < 1:
            raise ValueError(f"capacity must be >= 1 frame, got {self.capacity}")


class SelectorModule(Module):
    kind = "selector"
    Config = SelectorModuleConfig
    config: SelectorModuleConfig
    # the ports of ports(), opened as attributes by the runtime
    image_in: InPort[Image]
    predictions_in: InPort[Detections]
    annotations_out: OutPort
    ask_out: OutPort
    COMMANDS = {
        "refine": "start deciding frames (the counts start from zero)",
        "stop": "stop deciding frames (frames waiting for their partner are forgotten)",
        "stats": "images seen, asked (by cause), self-labelled, skipped, refused, pairing losses, "
                 "score histogram (JSON)",
    }
    SETTINGS = ("th_low", "th_high", "th_min")

    @classmethod
    def ports(cls, cfg: SelectorModuleConfig) -> tuple[PortSpec, ...]:
        # strict: every frame of the refinement stream is decided (the detector sends a few per second)
        return (PortSpec("image_in", cfg.image, "in", Image, strict=True, queue_size=64, handler=cls.on_image,
                         doc="frames of the refinement stream, rgb8 (connect `/detection/refine/image:o`)"),
                PortSpec("predictions_in", cfg.predictions, "in", Detections, strict=True, queue_size=64,
                         handler=cls.on_predictions,
                         doc="the detector's predictions, `image_seq` = the frame's seq "
                             "(connect `/detection/refine/predictions:o`)"),
                PortSpec("annotations_out", cfg.annotations, "out", Annotation, strict=True,
                         doc="self-labels (`annotator` self, `request_id` self-<seq>) "
                             "(connect to `/detection/refine/annotations:i`)"),
                PortSpec("ask_out", cfg.ask, "out", AnnotationRequest, strict=True,
                         doc="doubtful frames with their predictions, `request_id` ws-<seq>, `reason` "
                             "no_box/low_box/low_score (connect to `/AnnotationsPropagator/ask:i`)"))

    def configure(self) -> None:
        self.selector = Selector(library_config(SelectorConfig, self.config), self.config.capacity)

    def reconfigure(self, old: SelectorModuleConfig, new: SelectorModuleConfig) -> None:
        self.selector.set_config(library_config(SelectorConfig, new))

    def on_image(self, msg: Image) -> None:
        self._send(self.selector.put_image(msg))

    def on_predictions(self, msg: Detections) -> None:
        self._send(self.selector.put_predictions(msg))

    def _send(self, sel: Selection | None) -> None:
        if sel is None:
            return
        if sel.annotation is not None:
            self.annotations_out.write(sel.annotation)
        if sel.request is not None:
            self.ask_out.write(sel.request)

    def respond(self, words: list[Any]) -> str | None:
        cmd = str(words[0])
        if cmd not in ("refine", "stop", "stats"):
            return None
        if len(words) != 1:
            return f"fail usage: {cmd} (no arguments)"
        if cmd == "refine":
            self.selector.start()
            return "ok refining"
        if cmd == "stop":
            self.selector.stop()
            return "ok stopped"
        return "ok " + json.dumps(self.selector.stats())

    def status(self) -> dict[str, Any]:
        s = self.selector.stats()
        return {"active": s["active"], "seen": s["seen"], "asked": s["asked"], "self_labelled": s["self_labelled"],
                "skipped": s["skipped"], "refused": s["refused"], "idle": s["idle"],
                "pairing": s["pairing"]}
