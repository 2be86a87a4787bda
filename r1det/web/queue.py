"""The requests waiting for a person, and the checks on what a page answers.

:class:`AnnotationQueue` keeps the :class:`~r1det.bus.AnnotationRequest` s that reached the annotator, in
arrival order, until one of three things ends each of them:

* **answered**: the first valid answer wins (:meth:`AnnotationQueue.answer` returns the
  :class:`~r1det.bus.Annotation` to publish); a later answer to it is refused (409, ``already answered``);
* **timed out**: nobody answered within ``timeout`` seconds (:meth:`AnnotationQueue.expire`);
* **dropped**: more than ``max_pending`` requests wait (the oldest goes);
* **withdrawn**: the robot does not need it any more (:meth:`AnnotationQueue.withdraw`).

An answer is a JSON object ``{"request_id": str, "annotator": name, "boxes": [[x1, y1, x2, y2], ...],
"labels": [str, ...]}`` with boxes in pixels of the request's image. It is refused with a
:class:`ReplyError` (an HTTP status and a reason for the page), counted by reason, and nothing is
published, when: the body is not such an object, a box is not four finite numbers inside the image with
x1 < x2 and y1 < y2 (the rule of the tracker, :func:`r1det.refinement.tracking.check_boxes`), a label is
not a class name (:func:`r1det.detection.service.commands.valid_label`: no spaces, no slash), there are
more than ``max_boxes`` boxes, or the id is unknown, answered, timed out or dropped.
The queue needs no bus and no browser: the module wires it, the tests drive it with a settable clock.
"""
from __future__ import annotations

import numbers
import time
from collections import Counter, OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from r1det.bus.messages import Annotation, AnnotationRequest
from r1det.detection.service.commands import valid_label
from r1det.refinement.tracking import check_boxes


@dataclass(frozen=True)
class QueueConfig:
    """Settings of the request queue.

    Attributes:
        timeout: seconds a request waits for an answer before it is dropped and reported.
        max_pending: requests kept waiting; beyond, the oldest is dropped.
        max_boxes: boxes one answer may carry.
        remember: ended request ids remembered, so that a late answer is told why it is refused.
    """

    timeout: float = 120.0
    max_pending: int = 32
    max_boxes: int = 64
    remember: int = 1024

    def __post_init__(self) -> None:
        if not self.timeout > 0:
            raise ValueError(f"timeout must be positive (seconds), got {self.timeout}")
        if self.max_pending < 1 or self.max_boxes < 1 or self.remember < 1:
            raise ValueError("max_pending, max_boxes and remember must be at least 1")


class ReplyError(ValueError):
    """An answer refused: ``status`` is the HTTP status (400, 404, 409), ``reason`` a counter key,
    the message what the page shows."""

    def __init__(self, status: int, reason: str, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.reason = reason


@dataclass
class Pending:
    """A request waiting: the message and when it came (seconds, the queue's clock)."""

    request: AnnotationRequest
    since: float

    @property
    def image_seq(self) -> int:
        """The asked frame: the image's seq, else the request's."""
        return self.request.image.seq if self.request.image.seq >= 0 else self.request.seq


class AnnotationQueue:
    """Requests waiting for a person; first answer wins (module doc).

    Args:
        config: settings.
        clock: seconds, monotonic (tests pass a settable one).
    """

    def __init__(self, config: QueueConfig | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        self.config = config or QueueConfig()
        self.clock = clock
        self.pending: OrderedDict[str, Pending] = OrderedDict()
        #: request id -> how it ended ("answered by human:x", "timed out", "dropped")
        self.ended: OrderedDict[str, str] = OrderedDict()
        self.counts: Counter[str] = Counter()
        self.refused: Counter[str] = Counter()

    # ---------------------------------------------------------------- requests in
    def ask(self, request: AnnotationRequest) -> tuple[bool, list[str]]:
        """Queue ``request``. Returns whether it was accepted, and the ids of the requests that ended
        because of it (the oldest, dropped when the queue is full). A request with an empty or known id,
        or an image that is not RGB (rgb8 or jpeg), is refused and counted (``refused``: ``bad_request``,
        ``duplicate``)."""
        rid = request.request_id
        img = request.image
        if not rid or img.encoding not in ("rgb8", "jpeg") or img.width <= 0 or img.height <= 0:
            self.refused["bad_request"] += 1
            return False, []
        if rid in self.pending or rid in self.ended:
            self.refused["duplicate"] += 1
            return False, []
        self.counts["requests"] += 1
        self.pending[rid] = Pending(request, self.clock())
        gone = []
        while len(self.pending) > self.config.max_pending:
            old = next(iter(self.pending))
            self._end(old, "dropped: too many requests waiting")
            self.counts["dropped"] += 1
            gone.append(old)
        return True, gone

    def expire(self) -> list[str]:
        """End the requests older than ``timeout`` seconds; returns their ids (oldest first)."""
        now = self.clock()
        gone = [rid for rid, p in self.pending.items() if now - p.since >= self.config.timeout]
        for rid in gone:
            self._end(rid, "timed out")
            self.counts["timed_out"] += 1
        return gone

    def withdraw(self, request_id: str | None = None) -> list[str]:
        """End one open request (``request_id``) or all of them (None), as the tracker withdraws its ask;
        returns the ids ended."""
        gone = list(self.pending) if request_id is None else [request_id] if request_id in self.pending else []
        for rid in gone:
            self._end(rid, "withdrawn by the robot")
            self.counts["withdrawn"] += 1
        return gone

    def _end(self, rid: str, why: str) -> None:
        del self.pending[rid]
        self.ended[rid] = why
        while len(self.ended) > self.config.remember:
            self.ended.popitem(last=False)

    # ---------------------------------------------------------------- answers in
    def answer(self, body: Any) -> Annotation:
        """Check a page's answer (a decoded JSON value) and end its request: the first valid answer wins.

        Returns the Annotation to publish: the request's id and frame, ``annotator`` ``human:<name>``,
        boxes float32 [K, 4] xyxy pixels exactly as given (K may be 0: "nothing here").
        Raises ReplyError (counted in ``refused``), and nothing ends, for any fault listed in the module doc.
        """
        try:
            ann = self._check(body)
        except ReplyError as e:
            self.refused[e.reason] += 1
            raise
        self._end(ann.request_id, f"answered by {ann.annotator}")
        self.counts["answered"] += 1
        self.counts["boxes"] += len(ann.labels)
        return ann

    def _check(self, body: Any) -> Annotation:
        if not isinstance(body, dict):
            raise ReplyError(400, "malformed", "the answer must be a JSON object")
        unknown = set(body) - {"request_id", "annotator", "boxes", "labels"}
        if unknown:
            raise ReplyError(400, "malformed", f"unknown fields: {', '.join(sorted(unknown))}")
        rid = body.get("request_id")
        if not isinstance(rid, str):
            raise ReplyError(400, "malformed", "request_id must be a string")
        name = body.get("annotator")
        if not valid_label(name):
            raise ReplyError(400, "bad_name", "annotator must be a name of 1-64 letters, digits, '_', '.', '-'")
        p = self.pending.get(rid)
        if p is None:
            if rid in self.ended:
                raise ReplyError(409, "ended", f"request {rid!r} is no longer open: {self.ended[rid]}")
            raise ReplyError(404, "unknown_id", f"no request {rid[:80]!r}")
        boxes, labels = body.get("boxes"), body.get("labels")
        if not isinstance(boxes, list) or not isinstance(labels, list):
            raise ReplyError(400, "malformed", "boxes and labels must be lists")
        if len(boxes) > self.config.max_boxes:
            raise ReplyError(400, "too_many_boxes", f"at most {self.config.max_boxes} boxes, got {len(boxes)}")
        if not all(isinstance(b, list) and len(b) == 4 and all(_number(v) for v in b) for b in boxes):
            raise ReplyError(400, "bad_boxes", "each box must be four numbers [x1, y1, x2, y2] (pixels)")
        if not all(isinstance(lab, str) for lab in labels):
            raise ReplyError(400, "bad_labels", "labels must be strings")
        arr = np.asarray(boxes, np.float64).reshape(-1, 4)
        img = p.request.image
        why = check_boxes(arr, labels, img.width, img.height)
        if why is not None:
            reason = "bad_labels" if why.startswith("labels") else "bad_boxes"
            raise ReplyError(400, reason, why)
        return Annotation(seq=p.image_seq, stamp=p.request.stamp, request_id=rid, image_seq=p.image_seq,
                          boxes=arr.astype(np.float32), labels=list(labels), annotator=f"human:{name}")

    # ---------------------------------------------------------------- views
    def waiting(self) -> list[Pending]:
        """The open requests, oldest first."""
        return list(self.pending.values())

    def stats(self) -> dict[str, Any]:
        """Counts (requests, answered, boxes, timed_out, dropped, withdrawn), open requests, refusals by reason."""
        counts = {k: self.counts[k] for k in ("requests", "answered", "boxes", "timed_out", "dropped", "withdrawn")}
        return {**counts, "open": len(self.pending), "refused": dict(self.refused)}


def _number(v: Any) -> bool:
    """A JSON number (not a bool) that fits a float: an integer of 400 digits does not (OverflowError in
    numpy, found by the fuzz); non-finite floats are caught by the box check."""
    if not isinstance(v, numbers.Real) or isinstance(v, bool):
        return False
    return not isinstance(v, int) or abs(v) <= 2 ** 1023
