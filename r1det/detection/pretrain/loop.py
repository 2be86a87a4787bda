"""The pre-training loop: targets from the trunk cache, AdamW over the RPN and RoI head (and the tuned trunk
blocks, at ``trunk_lr_factor`` of the rate) on the schedule of
:mod:`r1det.detection.pretrain.schedule`, then the feature statistics of the trained stage."""

from __future__ import annotations

import functools
import math
import operator
import sys
import time

import numpy as np
import torch
from tqdm import tqdm

from r1det.detection.offline.extractor import FeatureExtractor
from r1det.detection.offline.feature_stats import PretrainNormalizer
from r1det.detection.offline.stage import OfflineStage
from r1det.detection.pretrain.config import PretrainConfig
from r1det.detection.pretrain.data import TrunkCache
from r1det.detection.pretrain.schedule import batches_per_epoch, lr_factor, planned_batches

LOSS_KEYS = ("loss_objectness", "loss_rpn_box_reg", "loss_classifier", "loss_box_reg")


def make_targets(cache: TrunkCache, indices: list[int], class_index: dict[str, int]) -> list[dict[str, torch.Tensor]]:
    """Targets for torchvision's RPN / RoIHeads: boxes Tensor[G, 4] and labels Tensor[G] in 1..C."""
    targets = []
    for i in indices:
        try:
            labels = [class_index[n] + 1 for n in cache.labels[i]]
        except KeyError as e:
            raise ValueError(f"frame {i} has label {e.args[0]!r}, not a pre-training class") from None
        targets.append({"boxes": cache.boxes[i].float().reshape(-1, 4),
                        "labels": torch.as_tensor(labels, dtype=torch.int64)})
    return targets


def train_stage(stage: OfflineStage, cache: TrunkCache, config: PretrainConfig) -> list[dict[str, float]]:
    """Train ``stage`` on ``cache``; returns the mean of each loss per epoch (an epoch cut short by
    ``config.train_minutes`` is reported with its ``batches`` count)."""
    class_index = {n: i for i, n in enumerate(stage.classes)}
    params = [p for p in stage.parameters() if p.requires_grad]
    tail = {id(p) for p in stage.trunk_tail.parameters()} if stage.trunk_tail is not None else set()
    groups = [{"params": [p for p in params if id(p) not in tail], "lr_scale": 1.0}]
    if tail:  # the tuned trunk blocks at a fraction of the head's rate
        groups.append({"params": [p for p in params if id(p) in tail], "lr_scale": config.trunk_lr_factor})
    opt = torch.optim.AdamW(groups, lr=config.lr, weight_decay=config.weight_decay)
    per_epoch = batches_per_epoch(len(cache), config.batch_size)
    total = planned_batches(len(cache), config.batch_size, config.epochs, config.max_batches)
    gen = torch.Generator().manual_seed(config.seed)
    history: list[dict[str, float]] = []
    stage.train()
    what = "RPN + RoI head" + (" + trunk blocks" if stage.trunk_tail is not None else "")
    bar = tqdm(total=total, desc=f"training {what}", unit="batch")
    start = time.monotonic()
    budget = config.train_minutes * 60.0 if config.train_minutes else math.inf
    it = 0
    for epoch in range(config.epochs):
        sums = {k: 0.0 for k in LOSS_KEYS}
        order = torch.randperm(len(cache), generator=gen).tolist()
        done = 0
        for b in range(per_epoch):
            elapsed = time.monotonic() - start
            if elapsed > budget or it >= total:
                break
            for group in opt.param_groups:
                scale = lr_factor(it, total, config.warmup_iters, elapsed / budget)
                group["lr"] = config.lr * group["lr_scale"] * scale
            idx = order[b * config.batch_size:(b + 1) * config.batch_size]
            trunk, sizes = cache.batch(idx)
            losses = stage(trunk, sizes, make_targets(cache, idx, class_index))
            # reduce, not sum(): the same additions without sum's int 0 start, so the type stays Tensor
            loss: torch.Tensor = functools.reduce(operator.add, losses.values())
            if not torch.isfinite(loss):
                raise FloatingPointError(f"non-finite loss at epoch {epoch}, batch {b}: {losses}")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, 10.0)
            opt.step()
            it += 1
            for k in LOSS_KEYS:
                sums[k] += float(losses[k].detach())
            done += 1
            bar.update(1)
            bar.set_postfix(epoch=epoch + 1, loss=f"{float(loss.detach()):.3f}")
        if done:
            history.append({k: v / done for k, v in sums.items()} | {"epoch": epoch + 1, "batches": done})
        if it >= total:
            break
        if done < per_epoch:
            print(f"training stopped by the {config.train_minutes} min cap in epoch {epoch + 1} "
                  f"after {done}/{per_epoch} batches", file=sys.stderr)
            break
    bar.close()
    stage.eval()
    return history


@torch.no_grad()
def feature_statistics(extractor: FeatureExtractor, cache: TrunkCache, n_frames: int, seed: int) -> PretrainNormalizer:
    """Normalisation statistics from the test-mode RoI features of ``n_frames`` pre-training frames."""
    rng = np.random.default_rng(seed)
    idx = sorted(rng.choice(len(cache), size=min(n_frames, len(cache)), replace=False).tolist())
    feats: list[torch.Tensor] = []
    for s in tqdm(range(0, len(idx), 8), desc="feature statistics", unit="batch"):
        trunk, sizes = cache.batch(idx[s:s + 8])
        feats.extend(f for _, f in extractor.extract_from_trunk(trunk, sizes, mode="test"))
    return PretrainNormalizer.from_features(torch.cat(feats))
