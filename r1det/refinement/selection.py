"""The weakly-supervised selector: score each predicted image, then self-label it, ask for it, or skip it.

The paper's *Weakly-supervised module* (Methods, "Weak-supervision system"), with its simplified scoring:

* **scoring function**: the image score is the mean of its box scores (no box: no score);
* **selection policy** (:func:`decide`): *ask* (active learning) when there is no box, when any box
  scores below ``th_min``, or when the image score is below ``th_low``; *self-label* (self-supervision)
  when the image score is above ``th_high``; otherwise *skip* the image.

:class:`Selector` applies the policy to the detector's refinement stream: it pairs each frame
(``Image``) with its predictions (``Detections``) by ``seq`` with a :class:`~r1det.bus.SeqJoin`, checks
the predictions (boxes inside the image, labels by the detector's rule), and turns the decision into the
message of the refinement protocol: a self-label ``Annotation(annotator="self")`` for the detector, or an
``AnnotationRequest`` (the frame and the predicted boxes) for the tracker. It is active only between
:meth:`Selector.start` and :meth:`Selector.stop`; it counts everything it sees in :meth:`Selector.stats`.

Scores are the detector's FALKON scores (kernel ridge regression outputs trained towards +1 / -1; the
detector keeps those > 0): not probabilities, and they can exceed 1. The default thresholds were chosen
from ``r1det bench selector``: see ``docs/selector.md``.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from r1det.bus import SeqJoin
from r1det.bus.messages import Annotation, AnnotationRequest, Detections, Image
from r1det.detection.service.commands import valid_label

ACTIONS = ("ask", "self", "skip")
#: why an image is asked, in the order the policy checks them
CAUSES = ("no_box", "low_box", "low_score")
#: why a pair (image, predictions) is refused before the policy
REFUSALS = ("bad_image", "size_mismatch", "box_outside", "bad_label", "bad_scores")
#: the fixed bins of the image-score histogram in :meth:`Selector.stats`: 0 to 2 in steps of 0.05,
#: plus one bin below and one above (FALKON scores are > 0 by default and rarely above 1.5)
HIST_EDGES = tuple(round(0.05 * k, 2) for k in range(41))
_BOX_SLACK = 0.5  # pixels a box may reach past the image border (rounding of refined boxes)


@dataclass(frozen=True)
class SelectorConfig:
    """The selection policy's thresholds, on the detector's score scale (FALKON scores).

    Attributes:
        th_low: an image whose score (mean box score) is below this is asked for (active learning).
        th_high: an image whose score is above this is self-labelled (self-supervision).
        th_min: an image with any box scoring below this is asked for, whatever its mean.
    Defaults: measured with ``r1det bench selector`` (``docs/selector.md``); the paper used 0.3 / 0.4 / 0.1
    on its detector's scale.
    """

    th_low: float = 0.3
    th_high: float = 0.5
    th_min: float = 0.1

    def __post_init__(self) -> None:
        parent = getattr(super(), "__post_init__", None)
        if parent is not None:
            parent()
        values = (self.th_low, self.th_high, self.th_min)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
            raise ValueError(f"th_low, th_high and th_min must be finite numbers, got {values}")
        if not self.th_min <= self.th_low <= self.th_high:
            raise ValueError(f"thresholds must satisfy th_min <= th_low <= th_high, got th_min={self.th_min}, "
                             f"th_low={self.th_low}, th_high={self.th_high}")


@dataclass(frozen=True)
class Decision:
    """What the policy decided for one image.

    Attributes:
        action: "ask", "self" or "skip".
        score: the image score (mean box score), None when there is no box.
        cause: for "ask", one of :data:`CAUSES`; "" otherwise.
        detail: a few words for people (the ``reason`` of a request, after the cause).
    """

    action: str
    score: float | None
    cause: str = ""
    detail: str = ""

    @property
    def reason(self) -> str:
        """``"<cause>: <detail>"`` for an ask (the request's ``reason``), "" otherwise."""
        return f"{self.cause}: {self.detail}" if self.cause else ""


def image_score(scores: Sequence[float] | np.ndarray) -> float | None:
    """The scoring function: the mean of the box scores [K]; None for K = 0."""
    s = np.asarray(scores, dtype=np.float64).reshape(-1)
    return float(s.mean()) if s.size else None


def decide(scores: Sequence[float] | np.ndarray, config: SelectorConfig,
           labels: Sequence[str] | None = None) -> Decision:
    """The selection policy on one image's box scores [K] (``labels``, optional, only name the low box).

    Ask if K = 0 (``no_box``), else if any score < ``th_min`` (``low_box``), else if the mean < ``th_low``
    (``low_score``); self-label if the mean > ``th_high``; skip otherwise (``th_low <= mean <= th_high``).
    """
    s = np.asarray(scores, dtype=np.float64).reshape(-1)
    score = image_score(s)
    if score is None:
        return Decision("ask", None, "no_box", "no detection")
    low = int(np.argmin(s))
    if s[low] < config.th_min:
        what = f"{labels[low]} " if labels is not None and low < len(labels) else ""
        return Decision("ask", score, "low_box", f"box {what}{s[low]:.3f} < th_min {config.th_min:g}")
    if score < config.th_low:
        return Decision("ask", score, "low_score", f"image score {score:.3f} < th_low {config.th_low:g}")
    if score > config.th_high:
        return Decision("self", score)
    return Decision("skip", score)


@dataclass(frozen=True)
class Selection:
    """One decided frame: the decision and the message to send (``annotation`` for self, ``request`` for ask)."""

    seq: int
    decision: Decision
    annotation: Annotation | None = None
    request: AnnotationRequest | None = None


def check_pair(image: Image, dets: Detections) -> str | None:
    """Why a frame and its predictions cannot be used (one of :data:`REFUSALS`), or None if they can.

    The frame must be rgb8 with a size; the predictions' size, when given, the frame's; every box inside
    the image (within half a pixel); every label by the detector's rule; K boxes with K scores and labels.
    """
    if image.encoding != "rgb8" or image.width <= 0 or image.height <= 0:
        return "bad_image"
    if dets.width and (dets.width, dets.height) != (image.width, image.height):
        return "size_mismatch"
    b = np.asarray(dets.boxes, dtype=np.float64).reshape(-1, 4)
    if len(dets.scores) != len(b) or len(dets.labels) != len(b) or not np.isfinite(dets.scores).all():
        return "bad_scores"
    if b.size and ((b[:, :2] < -_BOX_SLACK).any() or (b[:, 2] > image.width + _BOX_SLACK).any()
                   or (b[:, 3] > image.height + _BOX_SLACK).any()):
        return "box_outside"
    if not all(valid_label(lab) for lab in dets.labels):
        return "bad_label"
    return None


class Histogram:
    """Counts of values in the fixed bins ``edges`` (``[e_k, e_k+1)``), plus below and above."""

    def __init__(self, edges: Sequence[float] = HIST_EDGES) -> None:
        self.edges = np.asarray(edges, dtype=np.float64)
        self.counts = np.zeros(len(self.edges) - 1, dtype=np.int64)
        self.below = self.above = 0

    def add(self, value: float) -> None:
        if value < self.edges[0]:
            self.below += 1
        elif value >= self.edges[-1]:
            self.above += 1
        else:
            self.counts[int(np.searchsorted(self.edges, value, side="right")) - 1] += 1

    def to_dict(self) -> dict[str, Any]:
        return {"edges": [float(e) for e in self.edges], "counts": self.counts.tolist(),
                "below": self.below, "above": self.above}


class Selector:
    """The selection policy on the detector's refinement stream (frames and predictions paired by seq).

    Args:
        config: the thresholds (change them with :meth:`set_config`).
        capacity: frames kept per stream while waiting for their partner (:class:`SeqJoin`).

    Feed :meth:`put_image` and :meth:`put_predictions` (from any thread); each returns the
    :class:`Selection` of the frame it completed, or None.
    """

    def __init__(self, config: SelectorConfig | None = None, capacity: int = 30) -> None:
        self.config = config or SelectorConfig()
        self.capacity = capacity
        self.active = False
        self.sessions = 0
        self._reset()

    def _reset(self) -> None:
        self.join = SeqJoin(("image", "predictions"), self.capacity)
        self.seen = 0
        self.asked = dict.fromkeys(CAUSES, 0)
        self.self_labelled = 0
        self.skipped = 0
        self.refused = dict.fromkeys(REFUSALS, 0)
        self.idle = {"image": 0, "predictions": 0}  # inputs while stopped (ignored)
        self.hist = Histogram()
        self.box_hist = Histogram()

    # ------------------------------------------------------------------ control
    def start(self) -> None:
        """Begin a refinement session: the counts start from zero and frames are decided."""
        self._reset()
        self.active = True
        self.sessions += 1

    def stop(self) -> None:
        """End the session: waiting frames are forgotten (counted as *cleared*), later input is ignored."""
        self.active = False
        self.join.clear()

    def set_config(self, config: SelectorConfig) -> None:
        self.config = config

    # ------------------------------------------------------------------ input
    def put_image(self, msg: Image) -> Selection | None:
        """A frame of the refinement stream (its ``seq`` is the frame's)."""
        return self._put("image", msg.seq, msg)

    def put_predictions(self, msg: Detections) -> Selection | None:
        """The detector's predictions on frame ``msg.image_seq``."""
        return self._put("predictions", msg.image_seq, msg)

    def _put(self, stream: str, seq: int, msg: Image | Detections) -> Selection | None:
        if not self.active:
            self.idle[stream] += 1
            return None
        pair = self.join.put(stream, seq, msg)
        return None if pair is None else self.select(seq, pair[0], pair[1])

    # ------------------------------------------------------------------ policy
    def select(self, seq: int, image: Image, dets: Detections) -> Selection | None:
        """Decide frame ``seq`` and build its message; None (counted in ``refused``) for an unusable pair."""
        why = check_pair(image, dets)
        if why is not None:
            self.refused[why] += 1
            return None
        d = decide(dets.scores, self.config, dets.labels)
        self.seen += 1
        if d.score is not None:
            self.hist.add(d.score)
        for s in np.asarray(dets.scores, dtype=np.float64):
            self.box_hist.add(float(s))
        boxes = np.asarray(dets.boxes, dtype=np.float32).reshape(-1, 4)
        if d.action == "self":
            self.self_labelled += 1
            ann = Annotation(seq=seq, stamp=dets.stamp, request_id=f"self-{seq}", image_seq=seq, boxes=boxes.copy(),
                             labels=list(dets.labels), annotator="self", image=None)
            return Selection(seq, d, annotation=ann)
        if d.action == "ask":
            self.asked[d.cause] += 1
            req = AnnotationRequest(seq=seq, stamp=dets.stamp, request_id=f"ws-{seq}", image=image,
                                    boxes=boxes.copy(), labels=list(dets.labels),
                                    scores=np.asarray(dets.scores, np.float32).copy(), reason=d.reason)
            return Selection(seq, d, request=req)
        self.skipped += 1
        return Selection(seq, d)

    # ------------------------------------------------------------------ report
    def stats(self) -> dict[str, Any]:
        """Counts of the current (or last) session: images ``seen`` (decided), ``asked`` (by cause and
        ``total``), ``self_labelled``, ``skipped``, ``refused`` (by reason), ``idle`` (input while stopped),
        ``pairing`` (the SeqJoin's counts: what could not be paired, by reason), the ``image_scores`` and
        ``box_scores`` histograms (fixed bins :data:`HIST_EDGES`) and the thresholds."""
        return {"active": self.active, "sessions": self.sessions, "seen": self.seen,
                "asked": {**self.asked, "total": sum(self.asked.values())},
                "self_labelled": self.self_labelled, "skipped": self.skipped,
                "refused": {**self.refused, "total": sum(self.refused.values())}, "idle": dict(self.idle),
                "pairing": self.join.stats(), "image_scores": self.hist.to_dict(),
                "box_scores": self.box_hist.to_dict(),
                "thresholds": {"th_low": self.config.th_low, "th_high": self.config.th_high,
                               "th_min": self.config.th_min}}
