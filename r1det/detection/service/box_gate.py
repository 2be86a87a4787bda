"""Which blob boxes a teaching session takes: one frame in ``stride``, so the samples span the motion.

Why (measured with ``r1det bench naming --objects 3``, the e2e test's objects and seeds): 150
consecutive frames at 30 frames/s are 5 s of the teacher's motion. In the ``mixed`` motion the object
turns in the image plane at 0.36-0.6 rad/s, so 5 s show it in a third to a half of its orientations,
and a class taught there is not recognised in the others: ``flower_5`` shown in ``rotation2d`` was
named right on 16 % of the questions when taught from the blob's boxes, and on 21 % when taught from
the simulator's true boxes, so the blob's boxes (IoU >= 0.7 on 40 % of the flower's samples) were
not what failed. One frame in three spreads the 150 samples over 15 s, nearly a whole turn: 50 %.

The gate counts frames by their ``seq`` (the simulator's and the cameras' frame counter), not by the
clock, so the samples are the same however busy the machine is.
"""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class BoxGate:
    """Admits a box when its frame is at least ``stride`` frames after the last admitted one.

    Args:
        stride: frames between two samples (1: every frame).
    Attributes:
        skipped: boxes not admitted (too close to the previous sample).
    """

    stride: int = 1
    skipped: int = 0
    _last: int | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.stride < 1:
            raise ValueError(f"stride must be >= 1 frame, got {self.stride}")

    def admit(self, seq: int) -> bool:
        """True (and ``seq`` becomes the last sample) if the box of frame ``seq`` is to be used.

        A ``seq`` lower than the last admitted one (the source restarted its counter) starts afresh.
        """
        if self._last is not None and self._last <= seq < self._last + self.stride:
            self.skipped += 1
            return False
        self._last = seq
        return True
