"""Settings of one pre-training run (`r1det pretrain`), and the names of the frame caches they render."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass

from r1det.detection.pretrain.data import SimSceneConfig


@dataclass(frozen=True)
class PretrainConfig:
    """Pre-training settings.

    data: "sim" (the MuJoCo simulator) or "synthetic" (shapes on noise; tests and smoke runs).
    frames: training frames (half hand-held, half table-top for "sim"); eval_frames: test-object frames per
        scene kind for the recall; stats_frames: frames whose RoI features give the normalisation statistics.
    lr: AdamW learning rate with ``warmup_iters`` linear warm-up then cosine decay to 5 %.
    max_batches: training batches (the schedule is annealed over them; 0 = ``epochs`` full epochs). The
        default 2250 (one epoch of the 9000 frames) is a fixed budget, so a run is deterministic given the seed,
        and it fits, with rendering, in about 28 minutes on 2 CPU cores with the trunk's blocks 5-15 tuned;
        the shipped weights ran it (docs/benchmarks.md: 3 epochs of 3000 frames scored 0.029 less hand-held mAP
        on validation frames, the earlier 840-batch, frozen-trunk stage 0.063 less than that).
    trunk_lr_factor: learning rate of the tuned trunk blocks (``OfflineStageConfig.tuned_levels``) relative to
        ``lr``: they start from ImageNet weights, which a new head's rate would wash out.
    train_minutes: wall-clock cap on training (0 = no cap). With a cap, the schedule's progress is the larger
        of the batch fraction and the time fraction, so the learning rate is annealed by the time the cap
        stops training (the metrics record how many batches ran); without one it is purely per batch.
    """

    seed: int = 0
    data: str = "sim"
    frames: int = 9000
    eval_frames: int = 300
    stats_frames: int = 150
    epochs: int = 3
    batch_size: int = 4
    lr: float = 1e-3
    weight_decay: float = 1e-4
    warmup_iters: int = 100
    trunk_lr_factor: float = 0.1
    max_batches: int = 2250
    train_minutes: float = 0.0
    recall_iou: float = 0.5
    recall_top_n: int = 300
    scenes: SimSceneConfig = dataclasses.field(default_factory=SimSceneConfig)

    def __post_init__(self) -> None:
        if self.data not in ("sim", "synthetic"):
            raise ValueError(f"data must be 'sim' or 'synthetic', got {self.data!r}")
        if min(self.frames, self.eval_frames, self.stats_frames, self.epochs, self.batch_size) <= 0:
            raise ValueError("frames, eval_frames, stats_frames, epochs and batch_size must be positive")
        if not (self.lr > 0 and self.trunk_lr_factor > 0 and self.weight_decay >= 0 and self.warmup_iters >= 0
                and self.train_minutes >= 0 and self.max_batches >= 0):
            raise ValueError("expected lr > 0, trunk_lr_factor > 0, weight_decay >= 0, warmup_iters >= 0, "
                             "train_minutes >= 0, max_batches >= 0")

    def data_key(self, what: str) -> str:
        """Short hash naming a cache of the frames this configuration renders for ``what``."""
        d = {"what": what, "seed": self.seed, "data": self.data, "scenes": dataclasses.asdict(self.scenes),
             "n": self.frames if what == "train" else self.eval_frames}
        return hashlib.sha1(json.dumps(d, sort_keys=True).encode()).hexdigest()[:12]
