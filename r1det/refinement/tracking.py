"""The annotation tracker: propagates a human's boxes to the next frames and decides when to ask again.

Why one file of 710 lines: the policies below (quality causes, the one pending human ask, queued and held
asks, re-tracking the kept frames after an answer) act on the same tracks and frame history, in one order.

The paper's *Annotations tracker* (there Re3; here OpenCV's single-object trackers, one per box, see
:mod:`r1det.refinement.cvtrackers`). :class:`AnnotationTracker` has no bus and no threads: the module
(:mod:`r1det.modules.tracker`) calls it from one thread and publishes the :class:`Actions` it returns.

The stream of refinement frames goes through :meth:`AnnotationTracker.on_frame`: every frame is tracked
and the tracked boxes of the last ``history`` frames are kept by ``seq``. An ask of the selector
(:meth:`~AnnotationTracker.on_ask`, an ``AnnotationRequest`` for frame ``s``) is answered with the
tracked boxes of frame ``s`` (an ``Annotation`` with ``annotator="tracker"``) while their quality
holds, and otherwise forwarded to a human with one cause, checked in this order:

* ``no_tracks``: nothing to propagate (no human answer yet, the last one had no boxes, or frame ``s``
  was never tracked: older than the history);
* ``track_failed``: a track failed on or before frame ``s``: OpenCV's update said so, or less than
  ``min_inside`` of its box is inside the image, or the box collapsed (a side under ``min_box_px``);
  a failed track stays failed until the next human answer;
* ``overlap``: two boxes of different labels overlap with IoU > ``overlap_iou``;
* ``too_old``: the tracks were initialised more than ``max_time`` seconds before frame ``s`` was tracked;
* ``drift``: a holding track has drifted off its object: the detector's box of its label (scoring at least
  ``drift_score``) overlapped the human's box by ``drift_iou`` (IoU) or more on the answered frame, and on
  frame ``s`` the ask's boxes of that label overlap the track's box, none by ``drift_iou`` (MedianFlow's own
  check misses a box that slowly grows, shrinks or slides along a thin object);
* ``unseen``: the detector sees an object the tracks lack: a box of the ask scoring at least
  ``unseen_score``, of a label no holding track has, overlapping no holding track by more than
  ``unseen_iou`` (an object that came into view after the human's answer). A label a human left out of an
  answer although the detector saw it that sure on the asked frame is *refuted* and triggers this no more
  until ``stop`` (a distractor or a look-alike the detector names wrongly would otherwise ask the human at
  every ask). With ``unseen_asks`` > 1 the label must be unseen in that many asks in a row (a wrong name
  on a distractor changes from ask to ask). The human's guess then holds the tracks and these boxes.

Policies, chosen so that the output is a function of the inputs' order (and the injected clock):

* **One human ask at a time.** While one is pending, further asks are *queued* (at most ``max_queued``;
  the oldest is dropped and counted beyond) and frames are only *kept*, not tracked: the exploration
  is paused, the robot waits for the human. The answer re-initialises the tracks on the asked frame,
  the kept frames after it are tracked in order (so the new tracks reach the present), and then the
  queued asks are decided like new ones. A withdrawn ask (``interrupt``, ``stop``, or no answer
  within ``human_timeout`` seconds) drops the queued asks too (an absent human would otherwise be
  asked each of them in turn) and the kept frames are tracked with the old tracks.
* **An ask before its frame.** An ask for a frame newer than the newest frame received is *held* until
  that frame is tracked. If a newer frame comes first (frame ``s`` was lost), the ask's own image is
  tracked as frame ``s`` before it; also when more than ``max_held`` asks are held or one waits longer
  than ``hold_timeout`` seconds.
* **Pause / resume.** ``["pause", <cause>]`` when an ask goes to a human and none was pending;
  ``["resume"]`` when no human ask is pending any more (answered, withdrawn, timed out), unless an ask
  queued meanwhile goes to the human at once (then the exploration stays paused).

Bad input is dropped and counted (:meth:`AnnotationTracker.stats`, ``dropped``), never raised: asks
with an empty or repeated id or a non-RGB image; replies to unknown ids, to withdrawn ids (also logged),
with another frame's ``image_seq``, a number of boxes that is not the number of labels, non-finite
boxes, boxes outside the image or empty, labels not matching the detector's rule.
"""
from __future__ import annotations

import logging
import math
import re
import time
from collections import Counter, OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from r1det.boxes import clip, iou
from r1det.bus.messages import Annotation, AnnotationRequest, Image
from r1det.detection.service.commands import valid_label

log = logging.getLogger(__name__)

#: the causes of an ask sent to a human, in the order they are checked
CAUSES: tuple[str, ...] = ("no_tracks", "track_failed", "overlap", "too_old", "drift", "unseen")
_EDGE_TOLERANCE_PX = 1.0  # a human's box may reach this far past the image border (then it is clipped)


@dataclass(frozen=True)
class TrackerConfig:
    """Settings of :class:`AnnotationTracker`.

    Attributes:
        algorithm: OpenCV tracker (:func:`r1det.refinement.cvtrackers.available_algorithms`); the default
            is the trade-off measured by ``r1det bench tracker`` (docs/tracker.md).
        max_time: seconds after a human answer beyond which the tracks are too old to answer (20 s).
        overlap_iou: two boxes of different labels overlapping more than this IoU spoil the quality (0.7).
        human_timeout: seconds without an answer after which a human ask is withdrawn.
        history: frames whose tracked boxes and images are kept (by seq), for asks that come late and
            to re-track after a human answer.
        max_queued: asks kept while a human ask is pending (the oldest is dropped beyond).
        max_held: asks kept waiting for their frame.
        hold_timeout: seconds an ask waits for its frame before its own image is tracked instead.
        min_box_px: a tracked box with a side shorter than this (pixels, inside the image) has collapsed.
        min_inside: a tracked box with less than this fraction of its area inside the image has left it.
        check_unseen: whether a detector box of an ask scoring at least ``unseen_score``, of a label no
            holding track has and overlapping none by more than ``unseen_iou`` (IoU), sends the ask to a
            human (cause ``unseen``).
        unseen_asks: how many asks in a row such a box's label must be unseen in before the human is asked
            (a wrong name on a distractor flickers from label to label; an object that came into view keeps it).
        check_drift: whether a track that has drifted (:func:`drifted_tracks`: the detector's box of its label,
            scoring at least ``drift_score``, agreed with the human's by IoU ``drift_iou`` and now overlaps the
            track by less) sends the ask to a human (cause ``drift``). Off by default: on seed 2 it lifted the
            tracker's box mAP from 0.959 to 0.972 for one more human image per group (docs/tracker.md).
    """

    algorithm: str = "medianflow"
    max_time: float = 20.0
    overlap_iou: float = 0.7
    human_timeout: float = 120.0
    history: int = 64
    max_queued: int = 16
    max_held: int = 8
    hold_timeout: float = 2.0
    min_box_px: float = 4.0
    min_inside: float = 0.5
    check_unseen: bool = True
    unseen_score: float = 0.3
    unseen_iou: float = 0.3
    unseen_asks: int = 3
    check_drift: bool = False
    drift_score: float = 0.5
    drift_iou: float = 0.5

    def __post_init__(self) -> None:
        parent = getattr(super(), "__post_init__", None)
        if parent is not None:
            parent()
        if self.max_time <= 0 or self.human_timeout <= 0 or self.hold_timeout <= 0:
            raise ValueError("max_time, human_timeout and hold_timeout must be positive seconds")
        if not 0 < self.overlap_iou <= 1 or not 0 < self.min_inside <= 1 or not 0 <= self.unseen_iou < 1 \
                or not 0 < self.drift_iou <= 1:
            raise ValueError(f"overlap_iou, min_inside and drift_iou must be in (0, 1], unseen_iou in [0, 1), got "
                             f"{self.overlap_iou}, {self.min_inside}, {self.drift_iou}, {self.unseen_iou}")
        if not math.isfinite(self.unseen_score) or not math.isfinite(self.drift_score):
            raise ValueError(f"unseen_score and drift_score must be finite scores, got {self.unseen_score}, "
                             f"{self.drift_score}")
        if self.history < 1 or self.max_queued < 1 or self.max_held < 1 or self.min_box_px < 0 or self.unseen_asks < 1:
            raise ValueError("history, max_queued, max_held and unseen_asks must be >= 1, min_box_px >= 0")
        if not re.fullmatch(r"[a-z]+", self.algorithm):
            raise ValueError(f"algorithm must be a tracker name such as kcf or csrt, got {self.algorithm!r}")


class Track(Protocol):
    """What the tracker needs of a single-object tracker (:class:`~r1det.refinement.cvtrackers.CvTrack`)."""

    def init(self, image: np.ndarray, box: np.ndarray) -> bool: ...
    def update(self, image: np.ndarray) -> tuple[bool, np.ndarray]: ...


def default_track_factory(algorithm: str) -> Track:
    from r1det.refinement.cvtrackers import CvTrack

    return CvTrack(algorithm)


@dataclass
class Actions:
    """What one call asks the module to publish, in this order.

    Attributes:
        annotations: to the detector (``annotations:o``): the tracker's answers and the humans' answers.
        asks: to a human (``ask:o``).
        exploration: Bottle values for the explorer (``exploration:o``): ``["pause", cause]``, ``["resume"]``.
        withdrawn: ids of asks sent to a human that are no longer wanted (``withdraw:o``: the page takes them
            off).
    """

    annotations: list[Annotation] = field(default_factory=list)
    asks: list[AnnotationRequest] = field(default_factory=list)
    exploration: list[list[Any]] = field(default_factory=list)
    withdrawn: list[str] = field(default_factory=list)

    def extend(self, other: Actions) -> Actions:
        self.annotations += other.annotations
        self.asks += other.asks
        self.exploration += other.exploration
        self.withdrawn += other.withdrawn
        return self

    def __bool__(self) -> bool:
        return bool(self.annotations or self.asks or self.exploration or self.withdrawn)


@dataclass(frozen=True)
class FrameTracks:
    """The tracks on one frame.

    Attributes:
        seq: the frame's seq.
        boxes: float32 [K, 4] x1, y1, x2, y2 pixels, clipped to the image (a failed track keeps its last box).
        labels: K labels.
        failed: bool [K], True for a track that failed on this frame or before.
        age: seconds from the human answer that started these tracks to the tracking of this frame.
        agreed: bool [K], True for a track whose human box the detector's box of its label agreed with on the
            answered frame (:func:`drifted_tracks` checks only these); None: all of them.
    """

    seq: int
    boxes: np.ndarray
    labels: list[str]
    failed: np.ndarray
    age: float
    agreed: np.ndarray | None = None


@dataclass
class _Track:
    label: str
    track: Track
    box: np.ndarray       # float64 [4], clipped
    failed: bool = False
    agreed: bool = True   # the detector's box of this label agreed with the human's on the answered frame


@dataclass
class _Pending:
    ask: AnnotationRequest     # the selector's ask
    cause: str
    since: float               # clock seconds when it went to the human


def unseen_boxes(tracks: FrameTracks | None, boxes: np.ndarray, labels: list[str], scores: np.ndarray,
                 min_score: float, max_iou: float, refuted: frozenset[str] | set[str] = frozenset()) -> np.ndarray:
    """Bool [N]: detector box n (``boxes`` [N, 4] xyxy pixels, ``labels`` [N], ``scores`` [N]) scores at least
    ``min_score``, its label is neither refuted nor that of a holding track of ``tracks``, and it overlaps
    no holding track by more than ``max_iou`` (IoU)."""
    out = np.asarray(scores, np.float64).reshape(-1) >= min_score
    out &= np.array([lab not in refuted for lab in labels], bool).reshape(-1)
    if tracks is None or not out.any():
        return out
    ok = ~tracks.failed
    held = tracks.boxes[ok]
    if len(held) == 0:
        return out
    tracked = {lab for lab, k in zip(tracks.labels, ok) if k}
    out &= np.array([lab not in tracked for lab in labels], bool)
    return out & (iou(np.asarray(boxes, np.float32).reshape(-1, 4), held).max(axis=1) <= max_iou)


def agreeing(boxes: np.ndarray, labels: list[str], det_boxes: np.ndarray, det_labels: list[str],
             det_scores: np.ndarray, min_score: float, min_iou: float) -> np.ndarray:
    """Bool [K]: box k (``boxes`` [K, 4] xyxy pixels, ``labels`` [K]) has a detector box of its label
    (``det_boxes`` [N, 4], ``det_labels`` [N], ``det_scores`` [N]) scoring at least ``min_score`` that overlaps
    it by ``min_iou`` (IoU) or more."""
    b = np.asarray(boxes, np.float32).reshape(-1, 4)
    d = np.asarray(det_boxes, np.float32).reshape(-1, 4)
    if len(b) == 0 or len(d) == 0:
        return np.zeros(len(b), bool)
    ok = (iou(b, d) >= min_iou) & (np.asarray(det_scores, np.float64).reshape(1, -1) >= min_score)
    ok &= np.asarray(labels, dtype=object)[:, None] == np.asarray(det_labels, dtype=object)[None, :]
    return np.asarray(ok.any(axis=1), bool)


def drifted_tracks(tracks: FrameTracks | None, boxes: np.ndarray, labels: list[str], scores: np.ndarray,
                   min_score: float, min_iou: float) -> np.ndarray:
    """Int [K] over the tracks of ``tracks``: for track k, the index of the detector box (``boxes`` [N, 4] xyxy
    pixels, ``labels`` [N], ``scores`` [N]) that says it drifted, else -1.

    Track k drifted when it holds, the detector agreed with its human box (``tracks.agreed``, see
    :func:`agreeing`), the boxes of its label scoring at least ``min_score`` include one that overlaps its box
    (IoU > 0), and none of those overlaps it by ``min_iou`` or more; the index is the most overlapping of them.
    A box of its label elsewhere (a look-alike named wrongly) says nothing of the track; nor does the detector
    on an object whose box it drew otherwise than the human from the start (measured: without that condition
    the check asked the human again and again on such objects, docs/tracker.md)."""
    if tracks is None or len(tracks.labels) == 0:
        return np.zeros(0, np.int64)
    b = np.asarray(boxes, np.float32).reshape(-1, 4)
    sure = np.asarray(scores, np.float64).reshape(-1) >= min_score
    out = np.full(len(tracks.labels), -1, np.int64)
    if not sure.any():
        return out
    agreed = np.ones(len(tracks.labels), bool) if tracks.agreed is None else tracks.agreed
    m = iou(tracks.boxes, b)  # [K, N]
    for k, lab in enumerate(tracks.labels):
        near = np.flatnonzero(sure & np.array([lb == lab for lb in labels], bool) & (m[k] > 0))
        if agreed[k] and not tracks.failed[k] and len(near) and m[k, near].max() < min_iou:
            out[k] = near[np.argmax(m[k, near])]
    return out


def quality_cause(tracks: FrameTracks | None, overlap_iou: float, max_time: float, unseen: int = 0,
                  drifted: int = 0) -> str | None:
    """Why the tracks of one frame may not answer an ask (one of :data:`CAUSES`), or None when they may.

    Args:
        tracks: the frame's tracks (None: the frame was not tracked).
        overlap_iou: IoU above which two boxes of different labels overlap too much.
        max_time: seconds of track age beyond which they are too old.
        unseen: how many of the ask's detector boxes no track covers (:func:`unseen_boxes`).
        drifted: how many tracks the detector's boxes of their label contradict (:func:`drifted_tracks`).
    """
    if tracks is None or len(tracks.labels) == 0:
        return "no_tracks"
    if tracks.failed.any():
        return "track_failed"
    m = iou(tracks.boxes, tracks.boxes)  # [K, K]
    labels = np.asarray(tracks.labels, dtype=object)
    different = labels[:, None] != labels[None, :]
    if (np.triu(m, 1)[different] > overlap_iou).any():
        return "overlap"
    if tracks.age > max_time:
        return "too_old"
    if drifted:
        return "drift"
    if unseen:
        return "unseen"
    return None


def check_boxes(boxes: np.ndarray, labels: list[str], width: int, height: int) -> str | None:
    """Why a human's boxes on a ``width`` x ``height`` image are unusable, or None when they are fine.

    Args:
        boxes: [K, 4] x1, y1, x2, y2 pixels (K may be 0); labels: K labels.
    """
    b = np.asarray(boxes, np.float64)
    if b.size and (b.ndim != 2 or b.shape[1] != 4):
        return f"boxes must be K x 4, got shape {b.shape}"
    b = b.reshape(-1, 4)
    if len(b) != len(labels):
        return f"{len(b)} boxes but {len(labels)} labels"
    if not np.isfinite(b).all():
        return "boxes must be finite"
    if ((b[:, 2] <= b[:, 0]) | (b[:, 3] <= b[:, 1])).any():
        return "boxes must have x1 < x2 and y1 < y2"
    tol = _EDGE_TOLERANCE_PX
    if (b[:, :2] < -tol).any() or (b[:, 2] > width + tol).any() or (b[:, 3] > height + tol).any():
        return f"a box lies outside the {width}x{height} image"
    bad = [lab for lab in labels if not valid_label(lab)]
    if bad:
        return f"labels must be 1-64 letters, digits, '_', '.', '-' (first a letter or digit): {bad[:3]}"
    return None


class AnnotationTracker:
    """Multi-object annotation tracker with its quality check and the human-ask policy (module doc).

    Args:
        config: settings.
        clock: seconds, monotonic (injected: tests and the benchmark pass their own).
        track_factory: algorithm name -> a new single-object :class:`Track` (default: OpenCV's).
    """

    def __init__(self, config: TrackerConfig | None = None, clock: Callable[[], float] = time.monotonic,
                 track_factory: Callable[[str], Track] = default_track_factory) -> None:
        self.config = config or TrackerConfig()
        self.clock = clock
        self.track_factory = track_factory
        self.propagating = False
        self.counts: Counter[str] = Counter()   # asks, answered, sent, by cause, human answers, ...
        self.dropped: Counter[str] = Counter()  # bad input by kind
        self._reset()

    def _reset(self) -> None:
        self.tracks: list[_Track] = []
        self.init_time = 0.0
        self.init_seq = -1
        self.images: OrderedDict[int, np.ndarray] = OrderedDict()   # seq -> RGB, the last `history`
        self.tracked: OrderedDict[int, FrameTracks] = OrderedDict()  # seq -> its tracks, the last `history`
        self.last_tracked = -1
        self.pending: _Pending | None = None
        self.queued: deque[AnnotationRequest] = deque()
        self.held: list[tuple[float, AnnotationRequest]] = []  # (clock when held, ask), by seq
        self.withdrawn: deque[str] = deque(maxlen=256)
        self.known_ids: deque[str] = deque(maxlen=1024)       # ids asked lately (repeats are dropped)
        self.refuted: set[str] = set()  # labels a human left out although the detector was sure (no "unseen")
        self.unseen_streak: dict[str, int] = {}  # label -> consecutive asks in which it was unseen

    # ------------------------------------------------------------ commands
    def propagate(self) -> Actions:
        """Start tracking and answering asks (no-op when running)."""
        self.propagating = True
        return Actions()

    def stop(self) -> Actions:
        """Stop: withdraw the human ask, drop the queued and held asks, forget the tracks and frames."""
        actions = self.interrupt()
        self.dropped["held_at_stop"] += len(self.held)
        withdrawn = self.withdrawn
        self._reset()
        self.withdrawn = withdrawn  # a late answer to a withdrawn ask is still recognised
        self.propagating = False
        return actions

    def interrupt(self) -> Actions:
        """Withdraw the pending human ask (and the queued asks); resume the exploration if it was paused."""
        if self.pending is None:
            return Actions()
        self.counts["withdrawn"] += 1
        return self._withdraw("interrupted")

    def _withdraw(self, why: str) -> Actions:
        assert self.pending is not None
        rid = self.pending.ask.request_id
        log.info("human ask %s withdrawn (%s); %d queued asks dropped", rid, why, len(self.queued))
        self.withdrawn.append(rid)
        self.dropped["queued_withdrawn"] += len(self.queued)
        self.queued.clear()
        self.pending = None
        self._catch_up()  # the frames kept while waiting, with the old tracks
        return Actions(exploration=[["resume"]], withdrawn=[rid])

    # ------------------------------------------------------------ frames
    def on_frame(self, seq: int, image: np.ndarray) -> Actions:
        """Track frame ``seq`` (image RGB uint8 [H, W, 3]); returns the answers to asks that waited for it."""
        if not self.propagating:
            self.dropped["frame_not_propagating"] += 1
            return Actions()
        if self.images and seq <= next(reversed(self.images)):
            self.dropped["frame_stale"] += 1  # an old or repeated frame: tracking only goes forward
            return Actions()
        actions = Actions()
        # held asks for lost frames before this one: their own images stand in for the frames
        while self.held and self.held[0][1].seq < seq:
            _, ask = self.held.pop(0)
            self._keep(ask.seq, ask.image.data)
            actions.extend(self._decide(ask))
        self._keep(seq, image)
        return actions.extend(self._release_held())

    def _keep(self, seq: int, image: np.ndarray) -> None:
        self.images[seq] = image
        while len(self.images) > self.config.history:
            self.images.popitem(last=False)
        if self.pending is None:
            self._catch_up()
        else:
            self.counts["frames_kept_while_waiting"] += 1

    def _catch_up(self) -> None:
        """Track every kept frame newer than the last one tracked, in order."""
        for s in [s for s in self.images if s > self.last_tracked]:
            self._track(s, self.images[s])

    def _track(self, seq: int, image: np.ndarray) -> None:
        h, w = image.shape[:2]
        for t in self.tracks:
            if t.failed:
                continue
            ok, box = t.track.update(image)
            t.failed = not ok or not self._box_holds(box, w, h)
            if t.failed:
                self.counts["track_failures"] += 1
            else:
                t.box = clip(box, w, h)[0]
        self._record(seq)
        self.counts["frames_tracked"] += 1

    def _box_holds(self, box: np.ndarray, width: int, height: int) -> bool:
        """False when the box is not finite, mostly outside the image, or collapsed."""
        if not np.isfinite(box).all():
            return False
        inside = clip(box, width, height)[0]
        full = max(0.0, box[2] - box[0]) * max(0.0, box[3] - box[1])
        iw, ih = inside[2] - inside[0], inside[3] - inside[1]
        if full <= 0 or iw * ih < self.config.min_inside * full:
            return False
        return bool(min(iw, ih) >= self.config.min_box_px)

    def _record(self, seq: int) -> None:
        self.tracked[seq] = FrameTracks(
            seq=seq, boxes=np.array([t.box for t in self.tracks], np.float32).reshape(-1, 4),
            labels=[t.label for t in self.tracks], failed=np.array([t.failed for t in self.tracks], bool),
            age=self.clock() - self.init_time, agreed=np.array([t.agreed for t in self.tracks], bool))
        while len(self.tracked) > self.config.history:
            self.tracked.popitem(last=False)
        self.last_tracked = seq

    # ------------------------------------------------------------ asks
    def on_ask(self, ask: AnnotationRequest) -> Actions:
        """An ask of the selector for frame ``ask.seq``: answered, forwarded to a human, queued or held."""
        why = self._bad_ask(ask)
        if why:
            self.dropped[why] += 1
            log.warning("ask %r dropped: %s", ask.request_id, why)
            return Actions()
        self.known_ids.append(ask.request_id)
        self.counts["asks"] += 1
        if self.pending is not None:
            self._enqueue(ask)
            return Actions()
        newest = next(reversed(self.images)) if self.images else -1
        if ask.seq > newest:
            self._hold(ask)
            return self._release_held()
        return self._decide(ask)

    def _bad_ask(self, ask: AnnotationRequest) -> str | None:
        if not self.propagating:
            return "ask_not_propagating"
        if not ask.request_id or ask.request_id in self.known_ids:
            return "ask_bad_id"
        img = ask.image
        if img.encoding != "rgb8" or img.data.ndim != 3 or img.data.shape[0] < 1 or img.data.shape[1] < 1:
            return "ask_bad_image"
        return None

    def _enqueue(self, ask: AnnotationRequest) -> None:
        """Keep an ask until the pending human ask is answered (the oldest is dropped beyond ``max_queued``)."""
        self.queued.append(ask)
        if len(self.queued) > self.config.max_queued:
            old = self.queued.popleft()
            self.dropped["queue_full"] += 1
            log.warning("ask %s dropped: more than %d asks queued", old.request_id, self.config.max_queued)

    def _hold(self, ask: AnnotationRequest) -> None:
        self.held.append((self.clock(), ask))
        self.held.sort(key=lambda item: item[1].seq)

    def _release_held(self, now: float | None = None) -> Actions:
        """Decide the held asks whose frame has been tracked; track the own image of those held too long.
        While a human ask is pending, the held asks join the queue."""
        actions = Actions()
        now = self.clock() if now is None else now
        while self.held:
            since, ask = self.held[0]
            if self.pending is not None:
                self.held.pop(0)
                self._enqueue(ask)
            elif ask.seq <= self.last_tracked:
                self.held.pop(0)
                actions.extend(self._decide(ask))
            elif len(self.held) > self.config.max_held or now - since > self.config.hold_timeout:
                self.held.pop(0)
                self.counts["held_own_image"] += 1
                self._keep(ask.seq, ask.image.data)  # newer than every kept frame: tracked now
                actions.extend(self._decide(ask))
            else:
                break
        return actions

    def _decide(self, ask: AnnotationRequest) -> Actions:
        if self.pending is not None:  # a held ask decided while a human ask is pending
            self._enqueue(ask)
            return Actions()
        frame = self.tracked.get(ask.seq)
        if frame is None:
            self.counts["frame_missing"] += 1
        cfg = self.config
        unseen = self._persistent(unseen_boxes(frame, ask.boxes, ask.labels, ask.scores, cfg.unseen_score,
                                               cfg.unseen_iou, self.refuted) if cfg.check_unseen
                                  else np.zeros(len(ask.boxes), bool), ask.labels)
        drifted = (drifted_tracks(frame, ask.boxes, ask.labels, ask.scores, cfg.drift_score, cfg.drift_iou)
                   if cfg.check_drift else np.zeros(0, np.int64))
        cause = quality_cause(frame, cfg.overlap_iou, cfg.max_time, int(unseen.sum()), int((drifted >= 0).sum()))
        if cause is None:
            assert frame is not None
            self.counts["answered_by_tracker"] += 1
            return Actions(annotations=[Annotation(seq=ask.seq, stamp=ask.stamp, request_id=ask.request_id,
                                                   image_seq=ask.seq, boxes=frame.boxes.copy(),
                                                   labels=list(frame.labels), annotator="tracker")])
        self.counts["sent_to_human"] += 1
        self.counts[f"cause_{cause}"] += 1
        self.pending = _Pending(ask, cause, self.clock())
        return Actions(asks=[self._human_ask(ask, frame, cause, unseen, drifted)], exploration=[["pause", cause]])

    def _persistent(self, unseen: np.ndarray, labels: list[str]) -> np.ndarray:
        """Bool [N]: the ``unseen`` boxes whose label was unseen in this ask and in the ``unseen_asks - 1``
        asks decided before it (a wrong name on a distractor flickers from label to label; an object that
        came into view keeps its name)."""
        now = {lab for lab, u in zip(labels, unseen) if u}
        self.unseen_streak = {lab: self.unseen_streak.get(lab, 0) + 1 for lab in now}
        return unseen & np.array([self.unseen_streak.get(lab, 0) >= self.config.unseen_asks for lab in labels], bool)

    @staticmethod
    def _human_ask(ask: AnnotationRequest, frame: FrameTracks | None, cause: str,
                   unseen: np.ndarray, drifted: np.ndarray) -> AnnotationRequest:
        """The ask for a human: the frame, the best guess (the tracks that hold, a drifted one replaced by the
        detector's box that says so (``drifted``, int [K], :func:`drifted_tracks`), and the detector's boxes
        they do not cover (``unseen``, bool [N] over the ask's boxes); else the detector's)."""
        if frame is not None and (~frame.failed).any():
            ok = ~frame.failed
            tracked = frame.boxes.copy()
            for k, n in enumerate(drifted):
                if n >= 0:
                    tracked[k] = ask.boxes[n]
            boxes = np.concatenate([tracked[ok], ask.boxes[unseen]])
            labels = [lab for lab, k in zip(frame.labels, ok) if k] + [lab for lab, u in zip(ask.labels, unseen) if u]
            scores = np.concatenate([np.ones(int(ok.sum()), np.float32), ask.scores[unseen]])
        else:
            boxes, labels, scores = ask.boxes, list(ask.labels), ask.scores
        return AnnotationRequest(seq=ask.seq, stamp=ask.stamp, request_id=ask.request_id, image=ask.image,
                                 boxes=boxes, labels=labels, scores=scores, reason=cause)

    # ------------------------------------------------------------ human answers
    def on_reply(self, reply: Annotation) -> Actions:
        """A human's answer: re-initialises the tracks and goes to the detector with the ask's image."""
        p = self.pending
        if p is None or reply.request_id != p.ask.request_id:
            if reply.request_id in self.withdrawn:
                self.dropped["reply_withdrawn"] += 1
                log.info("answer to withdrawn ask %s (by %s) ignored", reply.request_id, reply.annotator)
            else:
                self.dropped["reply_unknown"] += 1
                log.warning("answer to unknown ask %r (by %s) dropped", reply.request_id, reply.annotator)
            return Actions()
        img = p.ask.image
        why = (f"image_seq {reply.image_seq} is not the asked frame {p.ask.seq}"
               if reply.image_seq != p.ask.seq else check_boxes(reply.boxes, reply.labels, img.width, img.height))
        if why is None and (not reply.annotator or reply.annotator in ("tracker", "self")):
            why = f"annotator {reply.annotator!r} is not a human"
        if why:
            self.dropped["reply_bad"] += 1
            log.warning("answer to %s dropped: %s", reply.request_id, why)
            return Actions()
        boxes = clip(np.asarray(reply.boxes, np.float64).reshape(-1, 4), img.width, img.height).astype(np.float32)
        self.counts["human_answers"] += 1
        self.pending = None
        self.refuted |= {lab for lab, s in zip(p.ask.labels, p.ask.scores)
                         if s >= self.config.unseen_score} - set(reply.labels)
        self.unseen_streak = {}
        cfg = self.config
        agreed = agreeing(boxes, list(reply.labels), p.ask.boxes, p.ask.labels, p.ask.scores, cfg.drift_score,
                          cfg.drift_iou)
        self._initialise(p.ask.seq, img.data, boxes, list(reply.labels), agreed)
        actions = Actions(annotations=[Annotation(seq=p.ask.seq, stamp=p.ask.stamp, request_id=p.ask.request_id,
                                                  image_seq=p.ask.seq, boxes=boxes, labels=list(reply.labels),
                                                  annotator=reply.annotator, image=img)])
        return actions.extend(self._after_human())

    def _initialise(self, seq: int, image: np.ndarray, boxes: np.ndarray, labels: list[str],
                    agreed: np.ndarray) -> None:
        """New tracks on frame ``seq`` (``agreed`` bool [K], :func:`agreeing`); the kept frames after it are
        tracked again with them."""
        h, w = image.shape[:2]
        self.tracks = []
        for box, label, ok in zip(boxes, labels, agreed):
            t = _Track(label, self.track_factory(self.config.algorithm), box.astype(np.float64), agreed=bool(ok))
            t.failed = not t.track.init(image, box) or not self._box_holds(box.astype(np.float64), w, h)
            self.tracks.append(t)
        self.init_time, self.init_seq = self.clock(), seq
        for s in [s for s in self.tracked if s >= seq]:
            del self.tracked[s]
        self._record(seq)
        self._catch_up()

    def _after_human(self) -> Actions:
        """The queued asks decided; resume unless one of them went to the human."""
        actions = Actions()
        while self.queued and self.pending is None:
            ask = self.queued.popleft()
            if ask.seq > self.last_tracked:
                self._hold(ask)
            else:
                actions.extend(self._decide(ask))
        if self.pending is None:
            actions.extend(self._release_held())
        if self.pending is None:
            actions.exploration = [["resume"]]
        else:  # still paused: a queued ask went to the human at once; no resume, no second pause
            actions.exploration = []
        return actions

    # ------------------------------------------------------------ time
    def tick(self) -> Actions:
        """Time-outs: the human ask after ``human_timeout``, the held asks after ``hold_timeout``."""
        actions = Actions()
        now = self.clock()
        if self.pending is not None and now - self.pending.since > self.config.human_timeout:
            self.counts["timed_out"] += 1
            actions.extend(self._withdraw(f"no answer in {self.config.human_timeout:g} s"))
        if self.pending is None:
            actions.extend(self._release_held(now))
        return actions

    # ------------------------------------------------------------ state
    def stats(self) -> dict[str, Any]:
        """Counters: asks answered by the tracker, sent to a human by cause, human answers, drops, state."""
        c = self.counts
        age = self.clock() - self.init_time if self.tracks else None
        return {
            "propagating": self.propagating,
            "algorithm": self.config.algorithm,
            "asks": c["asks"],
            "answered_by_tracker": c["answered_by_tracker"],
            "sent_to_human": c["sent_to_human"],
            "by_cause": {k: c[f"cause_{k}"] for k in CAUSES},
            "human_answers": c["human_answers"],
            "timed_out": c["timed_out"],
            "withdrawn": c["withdrawn"],
            "frames_tracked": c["frames_tracked"],
            "frames_kept_while_waiting": c["frames_kept_while_waiting"],
            "frame_missing": c["frame_missing"],
            "held_own_image": c["held_own_image"],
            "track_failures": c["track_failures"],
            "refuted": sorted(self.refuted),
            "tracks": len(self.tracks),
            "failed_tracks": sum(t.failed for t in self.tracks),
            "track_age_s": None if age is None else round(age, 3),
            "pending": None if self.pending is None else {"request_id": self.pending.ask.request_id,
                                                          "seq": self.pending.ask.seq, "cause": self.pending.cause,
                                                          "waiting_s": round(self.clock() - self.pending.since, 3)},
            "queued": len(self.queued),
            "held": len(self.held),
            "last_tracked": self.last_tracked,
            "dropped": dict(self.dropped),
        }


def image_of(msg: Image) -> np.ndarray | None:
    """The RGB array [H, W, 3] uint8 of a bus ``Image``, or None when it is not an rgb8 image."""
    if msg.encoding != "rgb8" or msg.data.ndim != 3 or msg.data.shape[2] != 3:
        return None
    return msg.data


__all__ = ["AnnotationTracker", "TrackerConfig", "Actions", "FrameTracks", "CAUSES",
           "quality_cause", "unseen_boxes", "drifted_tracks", "agreeing", "check_boxes", "image_of"]
