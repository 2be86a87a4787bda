"""``r1det bench detector``: the on-line detector on the 21 test objects, against a fine-tuned Faster R-CNN.

Why 420 lines: one benchmark's steps (render, learn, score, time, compare), each a function, run in one order.

One run on this machine measures (DESIGN.md §8, issue 4):

1. Supervised phase: the 21 test objects (``Catalog.test``), 150 hand-held frames each, rendered over
   the five iCubWorld-Transformations motions with the simulator's ground-truth boxes. Every frame goes
   through the off-line stage once (timed); then ``OnlineDetector.train`` adds the classes one by one on
   the cached features (median seconds to add one class), and ``retrain`` trains all of them on the
   whole dataset (seconds to train all 21: the model that is evaluated, as the paper's supervised phase
   sees all objects' data).
2. mAP (VOC07) on held-out hand-held frames (another scene seed: other teacher, phases and speeds), and on
   table-top frames of the five groups in arrangements A and B (the "before refinement" column of the
   paper's Table I; a frame's detections count for the classes in its ground truth).
3. Inference frames per second at 320x240, image in, ``OnlineDetector.predict`` out.
4. The baseline: torchvision Faster R-CNN with the same backbone weights, fine-tuned end to end on the
   same frames and boxes (see ``detector_baseline``) for its whole budget, evaluated on the same held-out
   frames: its best mAP within the budget (FALKON's should be at most 0.03 below it), the time it took to reach
   FALKON's mAP, and the ratio to FALKON's training time.

Prints a table (measure, value, target, pass/fail), writes JSON and a PNG figure next to it.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import os
import platform
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from tqdm import tqdm

from r1det.bench.detector_baseline import BaselineConfig, finetune, last_miss, time_to_reach
from r1det.bench.detector_cache import CachedExtractor
from r1det.bench.detector_data import HandheldSpec, TableSpec, handheld_frames, table_frames
from r1det.bench.detector_eval import above, predict_online, score, top1_breakdown
from r1det.bench.detector_report import TARGETS, format_table, map_gap_target, plot_report, speedup_verdict, table_rows
from r1det.detection.offline.extractor import ExtractorConfig, FeatureExtractor, shipped_weights_path
from r1det.detection.online.config import OnlineDetectorConfig
from r1det.detection.online.detector import OnlineDetector
from r1det.detection.pretrain.data import LabelledFrame
from r1det.eval.voc import VocResult

__all__ = ["DetectorBenchConfig", "BenchFrames", "render_frames", "learn_classes", "score_online",
           "inference_speed", "run_baseline", "speedup_and_targets", "run", "main"]


@dataclass(frozen=True)
class DetectorBenchConfig:
    """Benchmark settings (defaults: the full run; :meth:`quick` the short one).

    Attributes:
        seed: seed of the scenes (train seed 1000*seed+1, held-out 1000*seed+2) and of the baseline.
        n_objects: the first n test objects (``Catalog.test`` is ordered by group); 21 = all.
        train_frames / heldout_frames: hand-held frames per object for training / for the hand-held mAP.
        table_frames: head-camera views per (group, arrangement) for the table-top mAP.
        fps_frames: frames timed for inference (held-out frames, cycled if fewer).
        steps_between: simulator steps (1/30 s) between two hand-held renders.
        baseline_minutes: the baseline's training budget (iterations only). baseline_epochs: 0 = no cap.
        baseline_evals: evaluations spread over the budget (besides epoch ends and the end).
        baseline_until_falkon: stop the baseline at its first evaluation that reaches FALKON's hand-held mAP
            (faster; then its best mAP is not the best it reaches within the budget, which the accuracy
            target needs, so that target reads "n/a").
        eval_incremental: also score the model as it is after the 21 ``train`` calls, before ``retrain``.
        threads: torch CPU threads.
        test_proposals: RoIs per test image (0: the extractor's default).
    """

    seed: int = 0
    n_objects: int = 21
    train_frames: int = 150
    heldout_frames: int = 50
    table_frames: int = 10
    fps_frames: int = 200
    steps_between: int = 4
    baseline_minutes: float = 30.0
    baseline_epochs: int = 0
    baseline_evals: int = 5
    baseline_trainable_from: int = 8
    baseline_until_falkon: bool = False
    eval_incremental: bool = True
    threads: int = 2
    test_proposals: int = 0

    def __post_init__(self) -> None:
        if not 1 <= self.n_objects <= 21:
            raise ValueError(f"n_objects must be 1..21, got {self.n_objects}")
        for name in ("train_frames", "heldout_frames", "table_frames", "fps_frames", "steps_between", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.seed < 0 or self.baseline_epochs < 0 or self.baseline_evals < 0 or not self.baseline_minutes > 0:
            raise ValueError("expected seed >= 0, baseline_epochs >= 0, baseline_evals >= 0, baseline_minutes > 0")

    @classmethod
    def quick(cls, **overrides: Any) -> DetectorBenchConfig:
        """The ``--quick`` preset: 40 frames per object, 6 held-out, 4 views per table scene, 5-minute baseline."""
        base = dict(train_frames=40, heldout_frames=6, table_frames=4, fps_frames=100, baseline_minutes=5.0,
                    baseline_evals=9, eval_incremental=False)
        return cls(**{**base, **overrides})


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _voc_dict(result) -> dict[str, float]:
    return {str(k): float(v) for k, v in result.ap_per_class.items()}


@dataclass
class BenchFrames:
    """The rendered frames: object names, their groups, training / held-out hand-held and table-top frames."""

    names: list[str]
    groups: tuple[int, ...]
    train: list[LabelledFrame]
    heldout: list[LabelledFrame]
    table: list[LabelledFrame]
    render_s: float


def render_frames(config: DetectorBenchConfig) -> BenchFrames:
    """Render every frame of the benchmark with one simulator (320x240 head camera)."""
    from r1det.sim import MOTIONS, SimConfig, Simulator

    t0 = time.perf_counter()
    with Simulator(SimConfig(width=320, height=240, seed=config.seed)) as sim:
        objects = sim.catalog.test[: config.n_objects]
        names = [o.name for o in objects]
        groups = tuple(sorted({int(cast(int, o.group)) for o in objects}))  # test objects have a group
        train = handheld_frames(sim, names, HandheldSpec(config.train_frames, MOTIONS, train_seed(config),
                                                         config.steps_between), "render train (hand-held)")
        heldout = handheld_frames(sim, names, HandheldSpec(config.heldout_frames, MOTIONS, heldout_seed(config),
                                                           config.steps_between), "render held-out (hand-held)")
        table = table_frames(sim, TableSpec(groups, ("A", "B"), config.table_frames, config.seed))
    return BenchFrames(names, groups, train, heldout, table, time.perf_counter() - t0)


def train_seed(config: DetectorBenchConfig) -> int:
    return 1000 * config.seed + 1


def heldout_seed(config: DetectorBenchConfig) -> int:
    return 1000 * config.seed + 2


def learn_classes(cache: CachedExtractor, frames: BenchFrames, online_cfg: OnlineDetectorConfig,
                  eval_incremental: bool) -> tuple[OnlineDetector, dict[str, Any], dict[str, Any]]:
    """Add the classes one by one on cached features, then retrain all on the whole dataset (both timed).

    Returns:
        (detector, timing fields, {"class_reports", "retrain_reports", "dets_incremental" (or None)}).
    """
    detector = OnlineDetector(cache, online_cfg)
    misses_before = cache.misses
    add_s: dict[str, float] = {}
    reports = {}
    for k, name in enumerate(tqdm(frames.names, desc="add classes (FALKON)", unit="class", mininterval=2)):
        pairs = [(f.image, f.boxes) for f in frames.train if f.scene == k]
        t0 = time.perf_counter()
        reports[name] = dataclasses.asdict(detector.train(name, pairs))
        add_s[name] = time.perf_counter() - t0
    dets_incremental = predict_online(detector, frames.heldout, "eval incremental model") if eval_incremental else None
    t0 = time.perf_counter()
    retrain_reports = detector.retrain()
    train_all_s = time.perf_counter() - t0
    timing = {"add_class_s": add_s, "add_class_median_s": statistics.median(add_s.values()),
              "add_class_total_s": sum(add_s.values()), "train_all_s": train_all_s,
              "cache_misses_while_training": cache.misses - misses_before}
    extra = {"class_reports": reports, "retrain_reports": [dataclasses.asdict(r) for r in retrain_reports],
             "dets_incremental": dets_incremental}
    return detector, timing, extra


def score_online(detector: OnlineDetector, frames: BenchFrames, dets_incremental) -> dict[str, Any]:
    """Hand-held and table-top mAP of the trained detector (predictions on cached test-mode features).

    Also a diagnostic: the same model with every detection ranked (no score cut, still <= max_detections per
    image), as VOC mAP is usually computed; it shows how much recall the configured threshold costs. One
    prediction serves both: the detections above the threshold are those of ``predict`` at it.
    """
    names, table = frames.names, frames.table
    threshold = detector.config.score_threshold
    hand_ranked = predict_online(detector, frames.heldout, "eval hand-held", score_threshold=-math.inf)
    table_ranked = predict_online(detector, table, "eval table-top", score_threshold=-math.inf)
    dets_hand, dets_table = above(hand_ranked, threshold), above(table_ranked, threshold)
    hand = score(dets_hand, frames.heldout, names)
    hand_incr = score(dets_incremental, frames.heldout, names) if dets_incremental is not None else None

    def table_score(pred) -> VocResult:
        idx = [i for i, f in enumerate(table) if pred(f)]
        return score([dets_table[i] for i in idx], [table[i] for i in idx], names, per_frame_gt_classes=True)

    table_all = table_score(lambda f: True)
    hand_all = score(hand_ranked, frames.heldout, names)
    table_all_scores = score(table_ranked, table, names, per_frame_gt_classes=True)
    return {
        "handheld_map": hand.map, "handheld_ap": _voc_dict(hand),
        "handheld_top1": top1_breakdown(dets_hand, frames.heldout),
        "handheld_map_incremental": None if hand_incr is None else hand_incr.map,
        "handheld_ap_incremental": None if hand_incr is None else _voc_dict(hand_incr),
        "table_map": table_all.map, "table_ap": _voc_dict(table_all),
        "table_map_A": table_score(lambda f: f.source == "A").map,
        "table_map_B": table_score(lambda f: f.source == "B").map,
        "table_map_per_group": {str(g): {a: table_score(lambda f, g=g, a=a: f.scene == g and f.source == a).map
                                         for a in ("A", "B")} for g in frames.groups},
        "score_threshold": threshold,
        "handheld_map_all_scores": hand_all.map, "table_map_all_scores": table_all_scores.map,
    }


#: Frames of the inference set also timed through the extractor alone (its share of the time).
EXTRACT_SHARE_FRAMES = 40


def inference_speed(detector: OnlineDetector, extractor: FeatureExtractor, images: list[np.ndarray]) -> dict[str, Any]:
    """Frames per second of ``detector.predict`` with the real extractor, and the extractor's share.

    ``fps`` is frames over the whole loop's seconds (sustained throughput, hiccups of a shared VM
    included); the median frame time is given beside it. The share is measured on the same frames with
    ``predict`` and ``extract`` alternating frame by frame, so a drift of the machine's speed hits both.
    """
    detector.extractor = extractor  # the real extractor again: image in, detections out
    for img in images[:3]:
        detector.predict(img)  # warm-up (allocator, thread pool)
    frame_s = []
    for img in tqdm(images, desc="inference fps", unit="frame", mininterval=2):
        t0 = time.perf_counter()
        detector.predict(img)
        frame_s.append(time.perf_counter() - t0)
    predict_s, extract_s = [], []
    for img in tqdm(images[:EXTRACT_SHARE_FRAMES], desc="inference, extractor share", unit="frame", mininterval=2):
        t0 = time.perf_counter()
        detector.predict(img)
        t1 = time.perf_counter()
        extractor.extract([img], "test")
        predict_s.append(t1 - t0)
        extract_s.append(time.perf_counter() - t1)
    seconds = float(np.sum(frame_s))
    extract_median = float(np.median(extract_s))
    return {"fps": len(images) / seconds, "frames": len(images), "seconds": seconds, "resolution": "320x240",
            "what": "OnlineDetector.predict(image) with the real extractor, all trained classes",
            "frame_ms_median": 1000 * float(np.median(frame_s)),
            "frame_ms_p90": 1000 * float(np.percentile(frame_s, 90)),
            "extract_s_per_frame": extract_median,
            "classify_nms_refine_s_per_frame": max(0.0, float(np.median(predict_s)) - extract_median)}


def run_baseline(extractor: FeatureExtractor, frames: BenchFrames, config: DetectorBenchConfig,
                 falkon_map: float) -> dict[str, Any]:
    """Fine-tune the Faster R-CNN baseline for its whole budget (or until it reaches ``falkon_map`` with
    ``config.baseline_until_falkon``)."""
    bcfg = BaselineConfig(budget_s=60.0 * config.baseline_minutes, max_epochs=config.baseline_epochs,
                          evals=config.baseline_evals, seed=config.seed,
                          target_map=falkon_map if config.baseline_until_falkon else None,
                          trainable_from=config.baseline_trainable_from)

    def baseline_score(dets):
        r = score(dets, frames.heldout, frames.names)
        return r.map, _voc_dict(r)

    base = finetune(extractor.stage, frames.train, frames.heldout, frames.names, baseline_score, bcfg)
    return {
        "model": "torchvision FasterRCNN (r1det.bench.faster_rcnn.build_faster_rcnn)",
        "init": "backbone: EfficientNet-Lite0 ImageNet weights" + (
                    f", blocks of {'/'.join(extractor.stage.config.tuned_levels)} from the off-line stage"
                    if extractor.stage.trunk_tail is not None else "")
                + "; neck, RPN and box head: the off-line stage; box predictor: new (random)",
        "trainable": f"EfficientNet-Lite0 blocks {bcfg.trainable_from}-15, neck, RPN, box head, box predictor "
                     "(BatchNorm statistics frozen)",
        "optimizer": f"SGD lr {bcfg.lr} momentum {bcfg.momentum} weight decay {bcfg.weight_decay}, "
                     f"{bcfg.warmup_iters} warm-up iterations, batch {bcfg.batch_size}",
        "budget_s": bcfg.budget_s, "train_s": base.curve[-1].train_s,
        "curve": [dataclasses.asdict(p) for p in base.curve],
        "best_map": max(p.map for p in base.curve), "best_ap": base.ap_per_class,
        "time_to_reach_falkon_map_s": time_to_reach(base.curve, falkon_map),
        "last_miss_s": last_miss(base.curve, falkon_map), "stopped_because": base.stopped_because,
        "trainable_parameters": base.trainable_parameters, "total_parameters": base.total_parameters,
    }


def speedup_and_targets(timing: dict[str, Any], online: dict[str, Any], inference: dict[str, Any],
                        baseline: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """The "speedup" and "targets" sections of the JSON."""
    falkon_s, extract_s = timing["train_all_s"], timing["extract_train_s"]
    reach = baseline["time_to_reach_falkon_map_s"]
    ratio, ratio_low, is_bound, verdict = speedup_verdict(reach, baseline["last_miss_s"], baseline["budget_s"],
                                                          falkon_s)
    baseline_time = reach if reach is not None else baseline["budget_s"]
    speedup = {"ratio": ratio, "ratio_low": ratio_low, "is_lower_bound": is_bound, "verdict": verdict,
               "falkon_s": falkon_s,
               "falkon_with_extraction_s": falkon_s + extract_s,
               "ratio_with_extraction": baseline_time / (falkon_s + extract_s)}
    add, hand, fps = timing["add_class_median_s"], online["handheld_map"], inference["fps"]
    targets = {
        "add_class_s": {"value": add, "target": f"<= {TARGETS['add_class_s']}", "pass": add <= TARGETS["add_class_s"]},
        "handheld_map": {"value": hand, "target": f">= {TARGETS['handheld_map']}",
                         "pass": hand >= TARGETS["handheld_map"]},
        "fps": {"value": fps, "target": f">= {TARGETS['fps']}", "pass": fps >= TARGETS["fps"]},
        "speedup": {"value": ratio, "target": f">= {TARGETS['speedup']} at equal or better mAP",
                    "pass": verdict == "pass", "verdict": verdict},
        "map_gap": map_gap_target(hand, baseline),
    }
    return speedup, targets


def run(config: DetectorBenchConfig, weights: Path, quick: bool = False) -> dict[str, Any]:
    """Run the benchmark; returns the JSON dictionary (see the module docstring)."""
    from r1det.sim import MOTIONS

    t_start = time.perf_counter()
    load_before = os.getloadavg()
    torch.set_num_threads(config.threads)
    ex_cfg = ExtractorConfig()
    if config.test_proposals:
        ex_cfg = dataclasses.replace(ex_cfg, test_proposals=config.test_proposals)
    extractor = FeatureExtractor.from_weights(weights, ex_cfg)
    frames = render_frames(config)
    online_cfg = OnlineDetectorConfig()
    cache = CachedExtractor(extractor, getattr(torch, online_cfg.storage_dtype))
    train_imgs = [f.image for f in frames.train]
    extract_train_s = cache.precompute(train_imgs, "train", [torch.from_numpy(f.boxes) for f in frames.train],
                                       batch_size=online_cfg.extract_batch_size, desc="extract train features")
    extract_eval_s = cache.precompute([f.image for f in frames.heldout + frames.table], "test",
                                      batch_size=online_cfg.extract_batch_size, desc="extract held-out features")
    detector, timing, extra = learn_classes(cache, frames, online_cfg, config.eval_incremental)
    online = {**score_online(detector, frames, extra["dets_incremental"]),
              "class_reports": extra["class_reports"], "retrain_reports": extra["retrain_reports"]}
    inference = inference_speed(detector, extractor,
                                [frames.heldout[i % len(frames.heldout)].image for i in range(config.fps_frames)])
    baseline = run_baseline(extractor, frames, config, online["handheld_map"])
    timing = {"render_s": frames.render_s, "extract_train_s": extract_train_s,
              "extract_train_per_frame_s": extract_train_s / len(frames.train), "extract_eval_s": extract_eval_s,
              **timing}
    speedup, targets = speedup_and_targets(timing, online, inference, baseline)
    timing["total_s"] = time.perf_counter() - t_start
    return {
        "benchmark": "detector",
        "quick": quick,
        "config": {**dataclasses.asdict(config), "weights": str(weights), "weights_sha256": _sha256(weights),
                   "objects": frames.names, "groups": list(frames.groups), "motions": list(MOTIONS),
                   "train_scene_seed": train_seed(config), "heldout_scene_seed": heldout_seed(config),
                   "online_detector": dataclasses.asdict(online_cfg), "resolution": "320x240"},
        "machine": {"cpu_count": os.cpu_count(), "torch_threads": torch.get_num_threads(),
                    "load_average_before": list(load_before), "load_average_after": list(os.getloadavg()),
                    "python": platform.python_version(), "torch": torch.__version__, "platform": platform.platform()},
        "frames": {"train": len(frames.train), "heldout": len(frames.heldout), "table": len(frames.table),
                   "train_per_object": config.train_frames, "heldout_per_object": config.heldout_frames},
        "timing": timing, "online": online, "inference": inference, "baseline": baseline,
        "speedup": speedup, "targets": targets,
    }


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="r1det bench detector", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seed", type=int, default=0, help="scene and baseline seed (default 0)")
    p.add_argument("--json", type=Path, default=Path("bench_detector.json"), metavar="FILE",
                   help="write the results here (default bench_detector.json)")
    p.add_argument("--plot", type=Path, default=None, metavar="FILE", help="PNG figure (default: next to the JSON)")
    p.add_argument("--quick", action="store_true",
                   help="short run: 40 frames per object, 6 held-out, 5-minute baseline (< 20 min on 2 cores)")
    p.add_argument("--weights", type=Path, default=None, help="off-line stage weights (default: the shipped ones)")
    g = p.add_argument_group("sizes (override the full or --quick preset)")
    g.add_argument("--objects", type=int, default=None, help="first N test objects (default 21)")
    g.add_argument("--train-frames", type=int, default=None, help="hand-held training frames per object")
    g.add_argument("--heldout-frames", type=int, default=None, help="held-out hand-held frames per object")
    g.add_argument("--table-frames", type=int, default=None, help="views per table-top scene (group x A/B)")
    g.add_argument("--fps-frames", type=int, default=None, help="frames timed for inference speed")
    g.add_argument("--baseline-minutes", type=float, default=None, help="baseline training budget in minutes")
    g.add_argument("--baseline-epochs", type=int, default=None, help="cap on baseline epochs (0: none)")
    g.add_argument("--baseline-evals", type=int, default=None, help="baseline evaluations within the budget")
    g.add_argument("--baseline-until-falkon", action="store_true",
                   help="stop the baseline once it reaches FALKON's mAP (faster; no accuracy verdict)")
    g.add_argument("--threads", type=int, default=None, help="torch CPU threads (default 2)")
    g.add_argument("--test-proposals", type=int, default=None,
                   help="RoIs per test image (default: the extractor's, 100)")
    return p


def _config(a: argparse.Namespace) -> DetectorBenchConfig:
    names = {"objects": "n_objects", "train_frames": "train_frames", "heldout_frames": "heldout_frames",
             "table_frames": "table_frames", "fps_frames": "fps_frames", "baseline_minutes": "baseline_minutes",
             "baseline_epochs": "baseline_epochs", "baseline_evals": "baseline_evals", "threads": "threads",
             "test_proposals": "test_proposals"}
    overrides = {field: getattr(a, arg) for arg, field in names.items() if getattr(a, arg) is not None}
    overrides["seed"] = a.seed
    if a.baseline_until_falkon:
        overrides["baseline_until_falkon"] = True
    return DetectorBenchConfig.quick(**overrides) if a.quick else DetectorBenchConfig(**overrides)


def main(argv: list[str] | None = None) -> int:
    p = _parser()
    a = p.parse_args(argv)
    try:
        config = _config(a)
        weights = Path(a.weights) if a.weights is not None else shipped_weights_path()
    except (ValueError, FileNotFoundError) as exc:
        p.error(str(exc))
    if not weights.is_file():
        p.error(f"--weights {weights}: no such file")
    result = run(config, weights, quick=a.quick)
    plot = a.plot if a.plot is not None else a.json.with_suffix(".png")
    result["plot"] = str(plot)
    a.json.parent.mkdir(parents=True, exist_ok=True)
    plot.parent.mkdir(parents=True, exist_ok=True)
    plot_report(result, plot)
    a.json.write_text(json.dumps(result, indent=2))
    print(f"r1det bench detector{' --quick' if a.quick else ''}: {result['frames']['train']} training frames of "
          f"{config.n_objects} objects, {result['machine']['cpu_count']} CPU cores, "
          f"{result['machine']['torch_threads']} torch threads, load average before "
          f"{result['machine']['load_average_before'][0]:.1f}, weights {weights}")
    print(format_table(table_rows(result)))
    print(f"total {result['timing']['total_s']:.0f} s; JSON {a.json}; figure {plot}")
    sys.stdout.flush()
    return 0
