"""One `r1det pretrain` run: the frame caches it trains and measures on (reused from ``--cache-dir``), the
recall table, and the two jobs: train and ship (weights, metrics, model card) or evaluate saved weights.

Recipe: render frames -> run the frozen backbone once and cache its feature maps -> train on the cache ->
round the weights to their float16 storage -> feature statistics -> recall on test-object frames ->
write ``offline_stage.pt`` (atomically), ``offline_stage_metrics.json`` and ``MODEL_CARD.md``.
"""

from __future__ import annotations

import dataclasses
import json
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from r1det.detection.offline.backbone import EfficientNetLite0Backbone
from r1det.detection.offline.extractor import WEIGHTS_FILENAME, ExtractorConfig, FeatureExtractor
from r1det.detection.offline.feature_stats import PretrainNormalizer
from r1det.detection.offline.stage import OfflineStage, OfflineStageConfig
from r1det.detection.offline.weights import load_stage, round_to_storage, save_stage
from r1det.detection.pretrain.config import PretrainConfig
from r1det.detection.pretrain.data import TrunkCache, box_size_summary, build_cache
from r1det.detection.pretrain.frames import TEST_KINDS, test_frames, training_frames
from r1det.detection.pretrain.loop import feature_statistics, train_stage
from r1det.detection.pretrain.model_card import CARD_FILENAME, write_model_card
from r1det.detection.pretrain.recall import cache_recall
from r1det.detection.serialization import atomic_write_bytes

METRICS_FILENAME = "offline_stage_metrics.json"


def cached(path: Path | None, make, desc: str) -> tuple[TrunkCache, bool]:
    """(the TrunkCache at ``path`` if it exists, else ``make()`` saved there; whether it was loaded)."""
    if path is not None and path.is_file():
        print(f"{desc}: using cache {path}", file=sys.stderr)
        return TrunkCache.load(path), True
    cache = make()
    if path is not None:
        cache.save(path)
    return cache, False


@dataclass(frozen=True)
class PretrainRun:
    """What one invocation works with: its configuration, the instance split, the frozen trunk, caches."""

    config: PretrainConfig
    stage_config: OfflineStageConfig
    backbone: EfficientNetLite0Backbone
    pre_names: list[str]
    test_names: list[str]
    description: dict[str, Any]
    cache_dir: Path | None

    def cache_path(self, what: str) -> Path | None:
        return self.cache_dir / f"trunk_{what}_{self.config.data_key(what)}.pt" if self.cache_dir else None

    def train_cache(self) -> tuple[TrunkCache, bool]:
        make = lambda: build_cache(training_frames(self.config, self.pre_names), self.backbone,  # noqa: E731
                                   self.stage_config.size_divisible, total=self.config.frames, desc="training frames")
        return cached(self.cache_path("train"), make, "train")

    def test_cache(self, kind: str) -> TrunkCache:
        make = lambda: build_cache(test_frames(self.config, self.test_names, kind), self.backbone,  # noqa: E731
                                   self.stage_config.size_divisible, total=self.config.eval_frames,
                                   desc=f"test frames ({kind})")
        return cached(self.cache_path(f"test_{kind}"), make, f"test {kind}")[0]

    def recall_table(self, stage: OfflineStage) -> dict[str, dict[str, Any]]:
        """Recall per test scene kind, with the test boxes' size summary."""
        out = {}
        for kind in TEST_KINDS:
            cache = self.test_cache(kind)
            r = cache_recall(stage, cache, self.config.recall_iou, self.config.recall_top_n, f"recall ({kind})")
            out[kind] = {"frames": len(cache), "hits": r.hits, "total": r.total, "recall": r.recall,
                         "boxes": box_size_summary(cache)}
        return out


def evaluate_only(run: PretrainRun, weights: Path, out: Path) -> int:
    recall = run.recall_table(load_stage(weights).stage)
    print_recall(recall)
    atomic_write_bytes(out / "offline_stage_recall.json", json.dumps(recall, indent=2).encode())
    return 0


def train_and_ship(run: PretrainRun, out: Path, command: str) -> int:
    config = run.config
    t0 = time.time()
    train_cache, reused = run.train_cache()
    t_data = time.time() - t0
    classes = sorted({n for labels in train_cache.labels for n in labels})
    stage = OfflineStage(classes, run.stage_config)
    t1 = time.time()
    history = train_stage(stage, train_cache, config)
    t_train = time.time() - t1
    round_to_storage(stage)  # measure exactly what is shipped
    placeholder = PretrainNormalizer.from_stats(torch.zeros(stage.feature_dim), 1.0)
    extractor = FeatureExtractor(stage, placeholder, run.backbone, ExtractorConfig())
    normalizer = feature_statistics(extractor, train_cache, config.stats_frames, config.seed)
    recall = run.recall_table(stage)
    print_recall(recall)
    rpn = run.stage_config.rpn
    metrics = {
        "command": command,
        "config": dataclasses.asdict(config),
        "architecture": {"neck_channels": run.stage_config.neck.out_channels,
                         "anchor_sizes": [list(a) for a in rpn.anchor_sizes], "aspect_ratios": list(rpn.aspect_ratios),
                         "feature_dim": stage.feature_dim, "pre_nms_top_n": rpn.pre_nms_top_n,
                         "tuned_levels": list(run.stage_config.tuned_levels),
                         "nms_thresh": rpn.nms_thresh},
        "data": {"description": run.description, "train_frames": len(train_cache),
                 "train_sources": {s: train_cache.sources.count(s) for s in sorted(set(train_cache.sources))},
                 "train_instances": len(classes), "train_scenes": train_cache.num_scenes,
                 "train_boxes": box_size_summary(train_cache), "test_instances": len(run.test_names)},
        "losses": history,
        "recall": {k: {kk: vv for kk, vv in v.items() if kk != "boxes"} for k, v in recall.items()},
        "test_boxes": {k: v["boxes"] for k, v in recall.items()},
        "normalizer": {"mean_norm": normalizer.mean_norm, "stats_frames": config.stats_frames},
        "timing_s": {"data": t_data, "train": t_train, "data_from_cache_dir": reused},
        "machine": f"{platform.machine()} CPU, {torch.get_num_threads()} torch threads",
    }
    save_stage(out / WEIGHTS_FILENAME, stage, normalizer, {k: metrics[k] for k in ("config", "recall", "losses")})
    atomic_write_bytes(out / METRICS_FILENAME, json.dumps(metrics, indent=2).encode())
    write_model_card(out / CARD_FILENAME, metrics)
    print(f"wrote {out / WEIGHTS_FILENAME}, {out / METRICS_FILENAME}, {out / CARD_FILENAME}", file=sys.stderr)
    return 0


def print_recall(recall: dict[str, dict[str, Any]]) -> None:
    print(f"{'scenes':<14} {'frames':>7} {'gt':>6} {'recall':>8}")
    for kind, v in recall.items():
        print(f"{kind:<14} {v['frames']:>7} {v['total']:>6} {v['recall']:>8.4f}")
