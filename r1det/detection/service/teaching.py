"""Supervised teaching: pair each automatic box (the blobber's, tagged with the ``seq`` of its depth frame)
with the RGB frame of the same ``seq``, until a class has enough training frames.

The original application paired a blob with whatever RGB frame came next, so a moving object was
labelled with a box from another instant. Here images and boxes arrive on two ports, in any order and
with any delay: :class:`FrameBuffer` keeps the last RGB frames by ``seq``, and :class:`Collector` keeps
boxes whose frame has not arrived yet, so each sample is an image and the box measured on that very
image. Thread-safe (the two ports call in on their own threads).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np


class FrameBuffer:
    """The last ``capacity`` images by frame ``seq`` (oldest evicted first).

    Args:
        capacity: frames kept; at 30 frames/s, 90 frames cover 3 s of box latency.
    """

    def __init__(self, capacity: int = 90) -> None:
        if capacity <= 0:
            raise ValueError(f"capacity must be positive, got {capacity}")
        self.capacity = capacity
        self._frames: OrderedDict[int, np.ndarray] = OrderedDict()
        self._lock = threading.Lock()

    def put(self, seq: int, image: np.ndarray) -> None:
        """Keep ``image`` (uint8 [H, W, 3]) as frame ``seq``."""
        with self._lock:
            self._frames[seq] = image
            self._frames.move_to_end(seq)
            while len(self._frames) > self.capacity:
                self._frames.popitem(last=False)

    def get(self, seq: int) -> np.ndarray | None:
        with self._lock:
            return self._frames.get(seq)

    def __len__(self) -> int:
        with self._lock:
            return len(self._frames)


@dataclass
class Collector:
    """Training frames of one class, each an RGB image with the box measured on it.

    Args:
        label: the class being taught.
        target: frames to collect (150 in the paper).
        buffer: where the RGB frames are (see :class:`FrameBuffer`).
        min_side: boxes narrower or shorter than this (pixels) are refused.
        max_pending: boxes waiting for their frame; older ones are dropped.
    Attributes:
        samples: collected (image uint8 [H, W, 3], box float32 [4] xyxy pixels), in arrival order.
        refused: boxes refused (degenerate, outside the image, or never matched with a frame).
    """

    label: str
    target: int
    buffer: FrameBuffer
    min_side: float = 4.0
    max_pending: int = 90
    samples: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    refused: int = 0
    _pending: OrderedDict = field(default_factory=OrderedDict)
    _seen: set = field(default_factory=set)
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
        """A box (float [4] xyxy pixels) measured on frame ``image_seq``; paired now or when the frame comes."""
        box = np.asarray(box, np.float32).reshape(4)
        with self._lock:
            if len(self.samples) >= self.target or image_seq in self._seen:
                return
            if not np.isfinite(box).all() or min(box[2] - box[0], box[3] - box[1]) < self.min_side:
                self.refused += 1
                return
            image = self.buffer.get(image_seq)
            if image is None:
                self._pending[image_seq] = box
                while len(self._pending) > self.max_pending:
                    self._pending.popitem(last=False)
                    self.refused += 1
                return
            self._accept(image_seq, image, box)

    def add_image(self, seq: int, image: np.ndarray) -> None:
        """Called for each new RGB frame (after it was put in the buffer): pairs a waiting box."""
        with self._lock:
            box = self._pending.pop(seq, None)
            if box is not None and len(self.samples) < self.target:
                self._accept(seq, image, box)

    def _accept(self, seq: int, image: np.ndarray, box: np.ndarray) -> None:
        h, w = image.shape[:2]
        clipped = np.clip(box, 0, [w, h, w, h]).astype(np.float32)
        if min(clipped[2] - clipped[0], clipped[3] - clipped[1]) < self.min_side:
            self.refused += 1
            return
        self._seen.add(seq)
        self.samples.append((image, clipped))
