"""The pre-training schedule: how many batches run, and the learning-rate factor of each."""

from __future__ import annotations

import math


def batches_per_epoch(frames: int, batch_size: int) -> int:
    """Batches in one pass over ``frames`` training frames (the last one may be short)."""
    return math.ceil(frames / batch_size)


def planned_batches(frames: int, batch_size: int, epochs: int, max_batches: int = 0) -> int:
    """Batches the schedule is annealed over: ``epochs`` full epochs, capped at ``max_batches`` (0: no cap)."""
    total = batches_per_epoch(frames, batch_size) * epochs
    return min(total, max_batches) if max_batches else total


def lr_factor(it: int, total: int, warmup: int, time_fraction: float = 0.0) -> float:
    """Linear warm-up over ``warmup`` batches, then cosine from 1 to 0.05 over the rest."""
    if it < warmup:
        return (it + 1) / warmup
    progress = max((it - warmup) / max(1, total - warmup), time_fraction)
    return 0.05 + 0.95 * 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))
