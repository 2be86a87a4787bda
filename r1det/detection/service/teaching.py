"""Supervised teaching: pair each automatic box (the blobber's, tagged with the ``seq`` of its depth frame)
with the RGB frame of the same ``seq``, until a class has enough training frames.

The original application paired a blob with whatever RGB frame came next, so a moving object was
labelled with a box from another instant. Here images and boxes arrive on two ports, in any order and
with any delay: :class:`FrameBuffer` is a :class:`~r1det.bus.SeqJoin` of the last RGB frames and the
boxes still waiting for theirs, and hands each pair to the :class:`Collector` the box came from, so each
sample is an image and the box measured on that very image. Thread-safe (the two ports call in on their
own threads).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from r1det.bus.seqjoin import SeqJoin
from r1det.detection.service.box_gate import BoxGate


class _Box(NamedTuple):
    """A box waiting for its frame, and the collector it goes to."""

    collector: Collector
    box: np.ndarray


class FrameBuffer:
    """The last ``capacity`` RGB frames by ``seq``, joined with the boxes measured on them.

    Frames are kept whether or not a class is being taught (a box arrives after its frame). A box
    given by :meth:`Collector.add_box` waits here for its frame; when both are there the pair goes
    to that collector. A box that can never be paired (its frame was evicted or skipped) is refused
    by its collector. Pairing rules and counts: :class:`~r1det.bus.SeqJoin` (see :meth:`stats`).

    Args:
        capacity: frames kept; at 30 frames/s, 90 frames cover 3 s of box latency.
        pending: boxes kept waiting for their frame; older ones are refused.
    """

    def __init__(self, capacity: int = 90, pending: int = 90) -> None:
        if capacity <= 0 or pending <= 0:
            raise ValueError(f"capacity and pending must be positive, got {capacity}, {pending}")
        self.capacity = capacity
        self._join = SeqJoin(("image", "box"), (capacity, pending), on_match=self._paired, on_drop=self._dropped)

    def put(self, seq: int, image: np.ndarray) -> None:
        """Keep ``image`` (uint8 [H, W, 3]) as frame ``seq``; a box waiting for it is paired now."""
        self._join.put("image", seq, image)

    def get(self, seq: int) -> np.ndarray | None:
        """Frame ``seq`` if kept and not paired yet."""
        return self._join.peek("image", seq)

    def __len__(self) -> int:
        return self._join.pending("image")

    def stats(self) -> dict[str, Any]:
        """Frames and boxes received, paired and not paired (by reason): :meth:`SeqJoin.stats`."""
        return self._join.stats()

    def _add_box(self, seq: int, box: _Box) -> None:
        self._join.put("box", seq, box)

    @staticmethod
    def _paired(seq: int, image: np.ndarray, box: _Box) -> None:
        box.collector._accept(seq, image, box.box)

    @staticmethod
    def _dropped(stream: str, seq: int, item: Any, reason: str) -> None:
        if stream == "box" and reason != "duplicate":  # a box of a frame already collected is ignored
            item.collector._refuse()


@dataclass
class Collector:
    """Training frames of one class, each an RGB image with the box measured on it.

    Args:
        label: the class being taught.
        target: frames to collect (150 in the paper).
        buffer: where the RGB frames are, and the boxes wait for them (see :class:`FrameBuffer`).
        min_side: boxes narrower or shorter than this (pixels) are refused.
        gate: which valid boxes are used (see :class:`BoxGate`; default: every one).
    Attributes:
        samples: collected (image uint8 [H, W, 3], box float32 [4] xyxy pixels), in arrival order.
        refused: boxes refused (degenerate, outside the image, or never matched with a frame).
    """

    label: str
    target: int
    buffer: FrameBuffer
    min_side: float = 4.0
    gate: BoxGate = field(default_factory=BoxGate)
    samples: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    refused: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def __post_init__(self) -> None:
        if self.target <= 0:
            raise ValueError(f"target must be positive, got {self.target}")

    @property
    def done(self) -> bool:
        with self._lock:
            return len(self.samples) >= self.target

    @property
    def count(self) -> int:
        with self._lock:
            return len(self.samples)

    def samples_from(self, start: int, max_n: int) -> list[tuple[np.ndarray, np.ndarray]]:
        """Up to ``max_n`` collected samples from index ``start`` (a copy of the list slice)."""
        with self._lock:
            return list(self.samples[start : start + max_n])

    def add_box(self, image_seq: int, box: np.ndarray) -> None:
        """A box (float [4] xyxy pixels) measured on frame ``image_seq``; paired now or when the frame comes.

        A second box of a frame already collected is ignored."""
        box = np.asarray(box, np.float32).reshape(4)
        with self._lock:
            if len(self.samples) >= self.target:
                return
            if not np.isfinite(box).all() or min(box[2] - box[0], box[3] - box[1]) < self.min_side:
                self.refused += 1
                return
            if not self.gate.admit(image_seq):
                return
        self.buffer._add_box(image_seq, _Box(self, box))  # pairs at once (calling _accept) if the frame is there

    def add_image(self, seq: int, image: np.ndarray) -> None:
        """Called for each new RGB frame after it was put in the buffer; nothing left to do, since
        :meth:`FrameBuffer.put` already paired it with its waiting box (kept for the callers)."""

    def _accept(self, seq: int, image: np.ndarray, box: np.ndarray) -> None:
        """Frame ``seq`` and its box, from the buffer: a sample unless done or the box is off the image."""
        h, w = image.shape[:2]
        clipped = np.clip(box, 0, [w, h, w, h]).astype(np.float32)
        with self._lock:
            if len(self.samples) >= self.target:
                return
            if min(clipped[2] - clipped[0], clipped[3] - clipped[1]) < self.min_side:
                self.refused += 1
                return
            self.samples.append((image, clipped))

    def _refuse(self) -> None:
        """One of this collector's boxes will never meet its frame."""
        with self._lock:
            self.refused += 1
