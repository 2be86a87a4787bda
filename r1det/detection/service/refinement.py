"""One refinement round (``start refinement`` .. ``stop refinement``): scored frames offered for annotation
and kept by ``seq``, annotations in, their features extracted in batches as they arrive, and at the end the
annotated frames for :meth:`~r1det.detection.online.detector.OnlineDetector.refine_prepared`.

:class:`OfferedFrames` is the seam where frames offered are paired with their annotations by ``seq``
(bounded; the oldest is dropped first). Thread-safe: frames come from the worker, annotations from a port.
"""
from __future__ import annotations

import logging
import threading
from collections import OrderedDict
from collections.abc import Iterable

import numpy as np

from r1det.detection.online.dataset import Frame
from r1det.detection.online.detector import OnlineDetector
from r1det.detection.service.commands import valid_label
from r1det.detection.service.journal import AnnotationJournal

log = logging.getLogger(__name__)

#: One annotated frame: (image uint8 [H, W, 3], [(label, box float32 [4] xyxy pixels), ...]).
Sample = tuple[np.ndarray, list[tuple[str, np.ndarray]]]

#: Pixels a box may reach outside the image before the annotation is refused (it is clipped to the image).
BOX_MARGIN_PX = 2.0
#: Boxes with a side shorter than this (pixels, after clipping) are refused.
MIN_BOX_SIDE_PX = 2.0
#: Why an annotation is refused (the status's ``refused`` counts these).
REFUSALS = ("not_refining", "unknown_frame", "bad_label", "box_outside", "box_too_small", "bad_image",
            "not_journalled")


def check_annotation(boxes: np.ndarray, labels: list[str], width: int, height: int) -> tuple[np.ndarray, str | None]:
    """Boxes float32 [K, 4] xyxy pixels clipped to a ``width`` x ``height`` image, or the refusal reason
    (one of :data:`REFUSALS`): a label the detector could not learn (``train``'s rule), a box reaching more
    than :data:`BOX_MARGIN_PX` outside the image or with a side under :data:`MIN_BOX_SIDE_PX`."""
    b = np.asarray(boxes, np.float32).reshape(-1, 4)
    if len(b) != len(labels) or not all(valid_label(lab) for lab in labels):
        return b, "bad_label"
    if not np.isfinite(b).all() or (b[:, :2] < -BOX_MARGIN_PX).any() or (b[:, 2] > width + BOX_MARGIN_PX).any() \
            or (b[:, 3] > height + BOX_MARGIN_PX).any():
        return b, "box_outside"
    b = np.clip(b, 0, [width, height, width, height]).astype(np.float32)
    if ((b[:, 2] - b[:, 0]) < MIN_BOX_SIDE_PX).any() or ((b[:, 3] - b[:, 1]) < MIN_BOX_SIDE_PX).any():
        return b, "box_too_small"
    return b, None


class OfferedFrames:
    """The last ``capacity`` frames offered for annotation, by ``seq`` (oldest evicted first)."""

    def __init__(self, capacity: int) -> None:
        if capacity <= 0:
            raise ValueError(f"capacity must be positive, got {capacity}")
        self.capacity = capacity
        self._frames: OrderedDict[int, np.ndarray] = OrderedDict()

    def put(self, seq: int, image: np.ndarray) -> None:
        self._frames[seq] = image
        while len(self._frames) > self.capacity:
            self._frames.popitem(last=False)

    def get(self, seq: int) -> np.ndarray | None:
        return self._frames.get(seq)

    def __len__(self) -> int:
        return len(self._frames)


class RefinementSession:
    """Frames offered and annotations kept in one refinement round.

    Args:
        capacity: frames offered kept to pair with late annotations (``refine_buffer``).
        journal: where each accepted annotation is written (and fsync-ed) before it is acknowledged;
            None: kept in memory only.
    """

    def __init__(self, capacity: int, journal: AnnotationJournal | None = None, recovered: bool = False) -> None:
        self.journal = journal
        self.recovered = recovered  # rebuilt from the journal at start-up
        self._offered = OfferedFrames(capacity)
        self._samples: OrderedDict[int, Sample] = OrderedDict()  # by image seq, in order of first annotation
        self._annotator: dict[int, str] = {}                       # who gave each frame's (last) annotation
        self._prepared: dict[int, Frame] = {}                      # extracted samples, by image seq
        self._lock = threading.Lock()

    def offer(self, seq: int, image: np.ndarray) -> None:
        """Keep a frame just offered for annotation."""
        with self._lock:
            self._offered.put(seq, image)

    def annotate(self, image_seq: int, boxes: np.ndarray, labels: list[str], image: np.ndarray | None = None,
                 annotator: str = "") -> str | None:
        """Boxes [K, 4] (xyxy pixels) and K labels for frame ``image_seq`` (its image given, or one offered),
        given by ``annotator``. None if kept (written to the journal first), else why not (one of
        :data:`REFUSALS`). A frame annotated again replaces its annotation."""
        return self._keep(image_seq, boxes, labels, image, annotator, journal=True)

    def restore(self, image_seq: int, boxes: np.ndarray, labels: list[str], image: np.ndarray,
                annotator: str) -> str | None:
        """An annotation read back from the journal at start-up: kept as :meth:`annotate` keeps one, without
        journalling it again. None if kept, else why not."""
        return self._keep(image_seq, boxes, labels, image, annotator, journal=False)

    def _keep(self, image_seq: int, boxes: np.ndarray, labels: list[str], image: np.ndarray | None,
              annotator: str, journal: bool) -> str | None:
        with self._lock:
            if image is None:
                image = self._offered.get(image_seq)
            if image is None:
                return "unknown_frame"
            if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
                return "bad_image"
            clipped, refused = check_annotation(boxes, list(labels), image.shape[1], image.shape[0])
            if refused is not None:
                return refused
            if self.journal is not None and journal:
                try:
                    self.journal.append(image_seq, image, clipped, list(labels), annotator or "unknown")
                except OSError as e:  # e.g. a full disk: not acknowledged, so the annotator may send it again
                    log.error("annotation of frame %d not journalled (%s): refused", image_seq, e)
                    return "not_journalled"
            pairs = [(str(label), b) for b, label in zip(clipped, labels)]
            self._samples[image_seq] = (image, pairs)
            self._annotator[image_seq] = annotator or "unknown"
            self._prepared.pop(image_seq, None)
            return None

    def by_annotator(self) -> dict[str, int]:
        """Annotated frames per annotator (``self``, ``tracker``, ``teacher``, ``human:<name>``...)."""
        with self._lock:
            counts: dict[str, int] = {}
            for who in self._annotator.values():
                counts[who] = counts.get(who, 0) + 1
            return counts

    def pending(self) -> int:
        """Annotated frames whose features are not extracted yet."""
        with self._lock:
            return len(self._samples) - len(self._prepared)

    def prepare_some(self, detector: OnlineDetector, det_lock: threading.Lock) -> bool:
        """Extract one full batch (``extract_batch_size``) of annotated frames; False if none is ready.

        A batch that does not pass the detector's checks is left for :meth:`frames`, which raises the error.
        """
        step = detector.config.extract_batch_size
        with self._lock:
            todo = self._unprepared(self._samples.items())[:step]
        if len(todo) < step:
            return False
        try:
            with det_lock:
                frames = self._extract(detector, todo)
        except ValueError:
            return False
        with self._lock:
            for (seq, sample, _), frame in zip(todo, frames):
                if self._samples.get(seq) is sample:  # not annotated again meanwhile
                    self._prepared[seq] = frame
        return True

    def frames(self, detector: OnlineDetector) -> list[Frame]:
        """Every annotated frame, extracted (what is left is extracted now; the caller holds the detector
        lock), in order of first annotation. Raises the detector's ValueError for a bad annotation."""
        with self._lock:
            samples = list(self._samples.items())
            prepared = dict(self._prepared)
            rest = self._unprepared(samples)
        if rest:
            prepared.update((seq, f) for (seq, _, _), f in zip(rest, self._extract(detector, rest)))
        return [prepared[seq] for seq, _ in samples]

    def _unprepared(self, items: Iterable[tuple[int, Sample]]) -> list[tuple[int, Sample, bool]]:
        """(seq, sample, whether it is a self-label) of those of ``items`` not extracted yet; the caller holds
        the lock."""
        return [(seq, s, self._annotator[seq] == "self") for seq, s in items if seq not in self._prepared]

    @staticmethod
    def _extract(detector: OnlineDetector, todo: list[tuple[int, Sample, bool]]) -> list[Frame]:
        """The frames of ``todo``'s samples, a self-label's marked partial (the self-label rule's input)."""
        return detector.prepare_refinement([s for _, s, _ in todo], partial=[p for _, _, p in todo])

    def status(self) -> dict[str, int]:
        """Frames offered and annotated (the status's ``refine`` field, less the running total)."""
        with self._lock:
            return {"offered": len(self._offered), "annotated": len(self._samples)}


def human_images(by: dict[str, int]) -> int:
    """Frames of ``by`` (annotator -> frames) annotated by a person: everyone but ``self`` and ``tracker``."""
    return sum(n for who, n in by.items() if who not in ("self", "tracker"))
