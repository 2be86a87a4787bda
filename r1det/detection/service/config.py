"""The detector service's settings, importable without torch (the launcher reads module configs to check a
manifest, and ``r1det module detector --help`` lists them)."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class DetectorServiceConfig:
    """Settings of the detector's behaviour.

    train_frames: frames collected per ``train`` (150 in the paper). train_timeout: seconds to collect them.
    min_box_px: blob boxes with a side below this (pixels) are not used for training.
    train_stride: one blob box in this many frames is used, so that ``train_frames`` samples span
        ``train_frames * train_stride`` frames of the teacher's motion (see ``box_gate.py``).
    frame_buffer: RGB frames kept to pair with late boxes. refine_buffer: frames offered for annotation kept.
    refine_grace: seconds after ``stop refinement`` during which annotations still in flight are taken
        (the selector's and the tracker's last ones) before the model is updated.
    autoload: reload the ``last`` model (and dataset, if one was saved) at start.
    autosave_dataset: also save the dataset as ``last`` after each change (150 MB per class in float16:
        off by default; ``save dataset <name>`` saves it on demand).
    journal: write each accepted refinement annotation to ``<data_dir>/journal/`` (fsync-ed) before it
        is counted, so a killed detector recovers them at its restart (``journal.py``); off: memory only.
    """

    train_frames: int = 150
    train_timeout: float = 60.0
    min_box_px: float = 8.0
    train_stride: int = 3
    frame_buffer: int = 90
    refine_buffer: int = 600
    refine_grace: float = 1.0
    autoload: bool = True
    autosave_dataset: bool = False
    journal: bool = True

    def __post_init__(self) -> None:
        if min(self.train_frames, self.train_timeout, self.train_stride, self.frame_buffer, self.refine_buffer) <= 0:
            raise ValueError("train_frames, train_timeout, train_stride, frame_buffer and refine_buffer "
                             "must be positive")
        if self.refine_grace < 0:
            raise ValueError(f"refine_grace must be >= 0 seconds, got {self.refine_grace}")
