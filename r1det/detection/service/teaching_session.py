"""One ``train <label>``: blob boxes paired with RGB frames by ``seq`` (:class:`~r1det.detection.service.teaching.
Collector`), features extracted in batches while frames are still collected, then the class trained.

The session lives from the command until the class is trained (or the collection times out); what it
extracted lives and dies with it, so an aborted teaching cannot leak frames into the next one.
Thread-safe: boxes and frames come from the ports' threads, extraction from the worker's.
"""
from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from r1det.detection.online.dataset import Frame
from r1det.detection.online.detector import OnlineDetector
from r1det.detection.service.box_gate import BoxGate
from r1det.detection.service.teaching import Collector, FrameBuffer


@dataclass
class TrainRecord:
    """One class taught: frames used, seconds collecting them (features are extracted meanwhile) and
    seconds from the last frame to the trained class."""

    label: str
    frames: int
    collect_s: float
    train_s: float


class TeachingSession:
    """Collects and prepares the training frames of one class.

    Args:
        label: the class taught. target: frames to collect. buffer: the RGB frames by ``seq``.
        min_box_px: blob boxes with a side below this (pixels) are refused. started: clock time (s) of the command.
        stride: one box in this many frames is used (see :class:`r1det.detection.service.box_gate.BoxGate`).
    """

    def __init__(self, label: str, target: int, buffer: FrameBuffer, min_box_px: float, started: float,
                 stride: int = 1) -> None:
        self.collector = Collector(label, target, buffer, min_box_px, gate=BoxGate(stride))
        self.label = label
        self.started = started
        self.collect_s = 0.0          # seconds from the command to the last frame (set once collected)
        self.collected = False
        self._prepared: list[Frame] = []  # extracted training frames, in collection order
        self._n_prepared = 0              # collected samples already extracted
        self._lock = threading.Lock()

    # -------------------------------------------------------------- port threads
    def add_image(self, seq: int, image: np.ndarray) -> None:
        self.collector.add_image(seq, image)

    def add_box(self, image_seq: int, box: np.ndarray) -> None:
        self.collector.add_box(image_seq, box)

    def take_collected(self, now: float) -> bool:
        """True once, when the last frame has come (the caller then starts the training job)."""
        if self.collected or not self.collector.done:
            return False
        self.collected = True
        self.collect_s = now - self.started
        return True

    def timed_out(self, now: float, timeout: float) -> bool:
        return not self.collected and now - self.started > timeout

    # -------------------------------------------------------------- worker thread
    def prepare_some(self, detector: OnlineDetector, det_lock: threading.Lock) -> bool:
        """Extract the next full batch of collected samples (the slow part of training); False if none is ready."""
        step = detector.config.extract_batch_size
        with self._lock:
            start = self._n_prepared
        batch = self.collector.samples_from(start, step)
        if len(batch) < step:
            return False
        with det_lock:
            frames = detector.prepare(self.label, batch)
        with self._lock:
            self._prepared += frames
            self._n_prepared += len(batch)
        return True

    def train(self, detector: OnlineDetector) -> None:
        """Extract what is left and train the class (the caller holds the detector lock)."""
        samples = list(self.collector.samples)
        with self._lock:
            rest = detector.prepare(self.label, samples[self._n_prepared:]) if len(samples) > self._n_prepared else []
            frames = self._prepared + rest
        detector.train_prepared(self.label, frames)

    def record(self, train_s: float) -> TrainRecord:
        """What this teaching took, once the class is trained in ``train_s`` seconds."""
        return TrainRecord(self.label, self.collector.count, round(self.collect_s, 2), round(train_s, 2))

    def status(self, now: Callable[[], float]) -> dict[str, Any] | None:
        """The status's ``collecting`` field: None once collected."""
        if self.collected:
            return None
        c = self.collector
        return {"label": c.label, "have": c.count, "need": c.target, "refused": c.refused,
                "seconds": round(now() - self.started, 2)}
