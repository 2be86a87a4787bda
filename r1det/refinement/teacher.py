"""The simulated teacher: the human of benchmarks and demos, answering annotation requests from ground truth.

A request (``AnnotationRequest`` of frame ``s``) is answered with the simulator's true boxes of that very
frame (``GroundTruth`` with ``image_seq == s``, head camera): every object with at least
``min_visible_px`` visible pixels, labelled with its name (the objects' catalogue names, which are the
detector's class names in the demo), optionally only the names of an allow-list ``labels``. The answer is
``Annotation(request_id=<the request's>, image_seq=s, annotator="teacher")``.

Noise, off by default and seeded: each box coordinate jittered by a Gaussian of ``noise`` pixels
(standard deviation), each box missed with ``miss_prob``, each label replaced with ``wrong_label_prob``
by another label (of the allow-list, else of the frame's objects), and every answer ``delay`` seconds late.

Nothing is sent from a caller's thread by sleeping: :meth:`Teacher.ask` queues the request and
:meth:`Teacher.poll` returns the answers that are due (the module calls it from its port handler and
its periodic update). A request whose truth is not there waits ``truth_wait`` seconds and is then dropped
(``no_truth``, logged with whether its frame's truth was evicted or never came). The truth is kept for the
last ``truth_frames`` frames: two minutes of the simulator's 30 frames/s by default, as long as the tracker
waits for a human, because an ask can reach the teacher long after its frame (a busy machine scores few
frames a second, and asks queued while a human answers are decided after the answer).
"""
from __future__ import annotations

import logging
import math
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from r1det.bus.messages import Annotation, AnnotationRequest, GroundTruth
from r1det.detection.service.commands import valid_label

log = logging.getLogger(__name__)

#: why a request got no answer
DROPS = ("no_truth", "bad_request", "duplicate")


@dataclass(frozen=True)
class TeacherConfig:
    """What the teacher draws and how badly.

    Attributes:
        min_visible_px: objects with fewer visible pixels are not drawn (a person would not see them).
        labels: the names the teacher knows (empty: every object's name).
        camera: the camera whose ground truth is used.
        truth_frames: frames of ground truth kept (by ``image_seq``; the oldest go first): 3600, two minutes at
            30 frames/s, the tracker's ``human_timeout`` (a few hundred bytes each).
        truth_wait: seconds a request waits for its frame's ground truth before it is dropped.
        noise: box jitter, the standard deviation in pixels of each coordinate (0: exact boxes).
        miss_prob: probability that a box is left out. wrong_label_prob: that a label is wrong.
        delay: seconds between a request and its answer.
        seed: seed of the noise.
    """

    min_visible_px: int = 100
    labels: tuple[str, ...] = ()
    camera: str = "head"
    truth_frames: int = 3600
    truth_wait: float = 2.0
    noise: float = 0.0
    miss_prob: float = 0.0
    wrong_label_prob: float = 0.0
    delay: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        parent = getattr(super(), "__post_init__", None)
        if parent is not None:
            parent()
        if self.min_visible_px < 0 or self.truth_frames < 1:
            raise ValueError(f"min_visible_px must be >= 0 and truth_frames >= 1, got {self.min_visible_px}, "
                             f"{self.truth_frames}")
        for name in ("truth_wait", "noise", "delay"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v}")
        for name in ("miss_prob", "wrong_label_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1], got {getattr(self, name)}")
        bad = [lab for lab in self.labels if not valid_label(lab)]
        if bad:
            raise ValueError(f"labels must follow the detector's label rule, got {bad}")


@dataclass
class _Pending:
    request: AnnotationRequest
    image_seq: int
    arrived: float                      # clock seconds
    boxes: np.ndarray | None = None     # the answer, drawn once the truth is there
    labels: list[str] = field(default_factory=list)


class Teacher:
    """Answers requests from the ground truth of their frame.

    Args:
        config: what to draw and the noise. clock: seconds (monotonic), injectable for tests.
    """

    def __init__(self, config: TeacherConfig | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        self.config = config or TeacherConfig()
        self.clock = clock
        self.rng = np.random.default_rng(self.config.seed)
        self.truth: OrderedDict[int, GroundTruth] = OrderedDict()
        self.pending: OrderedDict[str, _Pending] = OrderedDict()
        self.counts = {"requests": 0, "images_annotated": 0, "boxes_drawn": 0}
        self.noise_counts = {"jittered": 0, "missed": 0, "wrong_label": 0, "delayed": 0}
        self.dropped = dict.fromkeys(DROPS, 0)
        self.truth_counts = {"received": 0, "other_camera": 0, "evicted": 0, "hidden": 0, "bad_label": 0,
                             "unknown_label": 0}

    def set_config(self, config: TeacherConfig) -> None:
        """New settings (the noise generator is re-seeded when the seed changes)."""
        if config.seed != self.config.seed:
            self.rng = np.random.default_rng(config.seed)
        self.config = config

    # ------------------------------------------------------------------ input
    def add_truth(self, gt: GroundTruth) -> None:
        """Keep the ground truth of frame ``gt.image_seq`` (the configured camera's only)."""
        self.truth_counts["received"] += 1
        if gt.camera != self.config.camera:
            self.truth_counts["other_camera"] += 1
            return
        self.truth.pop(gt.image_seq, None)
        self.truth[gt.image_seq] = gt
        while len(self.truth) > self.config.truth_frames:
            self.truth.popitem(last=False)
            self.truth_counts["evicted"] += 1

    def ask(self, request: AnnotationRequest) -> None:
        """Queue a request; its answer comes out of :meth:`poll` (``delay`` seconds later at least)."""
        self.counts["requests"] += 1
        image_seq = request.image.seq
        if not request.request_id or image_seq < 0 or request.image.width <= 0 or request.image.height <= 0:
            self.dropped["bad_request"] += 1
            return
        if request.request_id in self.pending:
            self.dropped["duplicate"] += 1
            return
        self.pending[request.request_id] = _Pending(request, image_seq, self.clock())

    # ------------------------------------------------------------------ output
    def poll(self) -> list[Annotation]:
        """The answers due now, in request order; drops (``no_truth``) the requests that waited too long."""
        now = self.clock()
        out: list[Annotation] = []
        for rid in list(self.pending):
            p = self.pending[rid]
            if p.boxes is None:
                gt = self.truth.get(p.image_seq)
                if gt is None:
                    if now - p.arrived >= self.config.truth_wait:
                        del self.pending[rid]
                        self.dropped["no_truth"] += 1
                        self._log_no_truth(rid, p.image_seq)
                    continue
                p.boxes, p.labels = self.draw(gt, p.request.image.width, p.request.image.height)
            if now - p.arrived < self.config.delay:
                continue
            del self.pending[rid]
            if self.config.delay > 0:
                self.noise_counts["delayed"] += 1
            self.counts["images_annotated"] += 1
            self.counts["boxes_drawn"] += len(p.labels)
            out.append(Annotation(seq=p.image_seq, request_id=rid, image_seq=p.image_seq, boxes=p.boxes,
                                  labels=p.labels, annotator="teacher", image=None))
        return out

    def _log_no_truth(self, rid: str, image_seq: int) -> None:
        kept = list(self.truth)
        if kept and image_seq < kept[0]:
            why = (f"its truth was evicted: only frames {kept[0]}..{kept[-1]} are kept "
                   f"(truth_frames {self.config.truth_frames})")
        else:
            why = f"no truth came for it within {self.config.truth_wait:g} s" + (
                f" (newest frame {kept[-1]})" if kept else " (no truth received yet)")
        log.warning("request %s for frame %d dropped: %s", rid, image_seq, why)

    # ------------------------------------------------------------------ drawing
    def draw(self, gt: GroundTruth, width: int, height: int) -> tuple[np.ndarray, list[str]]:
        """The boxes (float32 [K, 4] xyxy pixels, inside ``width`` x ``height``) and labels drawn for ``gt``."""
        cfg = self.config
        keep = []
        for k, lab in enumerate(gt.labels):
            if int(gt.visible_px[k]) < cfg.min_visible_px:
                self.truth_counts["hidden"] += 1
            elif not valid_label(lab):
                self.truth_counts["bad_label"] += 1
            elif cfg.labels and lab not in cfg.labels:
                self.truth_counts["unknown_label"] += 1
            else:
                keep.append(k)
        boxes = np.asarray(gt.boxes, np.float64)[keep].reshape(-1, 4)
        labels = [gt.labels[k] for k in keep]
        pool = sorted(set(cfg.labels) if cfg.labels else set(labels))
        if cfg.miss_prob > 0 and len(labels):
            kept = self.rng.random(len(labels)) >= cfg.miss_prob
            self.noise_counts["missed"] += int((~kept).sum())
            boxes, labels = boxes[kept], [lab for lab, k in zip(labels, kept) if k]
        if cfg.wrong_label_prob > 0:
            for i, lab in enumerate(labels):
                others = [x for x in pool if x != lab]
                if others and self.rng.random() < cfg.wrong_label_prob:
                    labels[i] = others[int(self.rng.integers(len(others)))]
                    self.noise_counts["wrong_label"] += 1
        if cfg.noise > 0 and len(boxes):
            boxes = boxes + self.rng.normal(0.0, cfg.noise, boxes.shape)
            self.noise_counts["jittered"] += len(boxes)
        boxes[:, 0::2] = boxes[:, 0::2].clip(0, width)
        boxes[:, 1::2] = boxes[:, 1::2].clip(0, height)
        x1, x2 = np.minimum(boxes[:, 0], boxes[:, 2]), np.maximum(boxes[:, 0], boxes[:, 2])
        y1, y2 = np.minimum(boxes[:, 1], boxes[:, 3]), np.maximum(boxes[:, 1], boxes[:, 3])
        return np.stack([x1, y1, x2, y2], axis=1).astype(np.float32).reshape(-1, 4), labels

    # ------------------------------------------------------------------ report
    def stats(self) -> dict[str, Any]:
        """``requests``, ``images_annotated``, ``boxes_drawn``, ``noise`` (boxes by noise kind), ``dropped``
        (requests by reason), ``pending`` (requests waiting), ``truth`` (ground truth received, kept, and
        objects not drawn: ``hidden`` below min_visible_px, ``bad_label``, ``unknown_label``)."""
        return {**self.counts, "noise": dict(self.noise_counts),
                "dropped": {**self.dropped, "total": sum(self.dropped.values())}, "pending": len(self.pending),
                "truth": {**self.truth_counts, "kept": len(self.truth)}}
