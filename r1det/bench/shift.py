"""``r1det bench shift``: what each factor of the table's domain shift costs the detector taught in hand.

The on-line detector learns the 21 test objects from hand-held frames (``r1det bench detector``'s
supervised phase: ``--train-frames`` per object over the five motions, ground-truth boxes, the shipped
off-line stage), then is scored, without any refinement, on head-camera views of each test group's
table in one arrangement (A by default): with every factor of :mod:`r1det.sim.shift` on (the default
scene), with each factor off in turn (its cost among the others), with each factor alone (its cost on
the plain table) and with none (the plain table). The views (head poses) are the same in every row.
A group is scored on its own objects (VOC07 mAP at IoU 0.5): a detection of one of them is a false
positive wherever that object is not, a distractor included, and detections of the other groups'
objects are left out, as the paper scores a group's sequence.

Prints a table (rows: scenes, columns: groups, their mean, the mean of the detections above the detector's
threshold, and the RPN's proposal recall at IoU 0.5: the most any classifier on those proposals can find; the
mAP ranks every detection, as the VOC devkit and ``r1det bench refinement`` do) and writes JSON and a PNG
figure (mean mAP per row).
``r1det sim shift`` draws one view per factor.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["ShiftBenchConfig", "SCENES", "scenes", "run", "main"]


@dataclass(frozen=True)
class ShiftBenchConfig:
    """Settings (defaults: the full run; :meth:`quick` the short one).

    Attributes:
        seed: catalog-independent scene seed (hand-held scenes 1000*seed+1, as ``bench detector``; head poses).
        train_frames: hand-held training frames per object.
        views: head-camera views per group and scene row.
        arrangement: "A" or "B".
        threads: torch CPU threads.
        rows: the rows to run, by key (:func:`row_key`: "all", "none", "-poses" for without poses, "poses"
            for poses only); empty: every row. "all" is always run (the others' change is from it).
    """

    seed: int = 0
    train_frames: int = 150
    views: int = 20
    arrangement: str = "A"
    threads: int = 2
    rows: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.seed < 0 or self.train_frames < 1 or self.views < 1 or self.threads < 1:
            raise ValueError("expected seed >= 0 and train_frames, views, threads >= 1")
        if self.arrangement not in ("A", "B"):
            raise ValueError(f"arrangement must be A or B, got {self.arrangement!r}")
        known = [row_key(label) for label, _ in scenes()]
        unknown = [r for r in self.rows if r not in known]
        if unknown:
            raise ValueError(f"unknown row(s) {', '.join(unknown)}; known: {', '.join(known)}")

    @classmethod
    def quick(cls, **overrides: Any) -> ShiftBenchConfig:
        """The ``--quick`` preset: 40 hand-held frames per object, 8 views per group."""
        return cls(**{"train_frames": 40, "views": 8, **overrides})


def scenes() -> list[tuple[str, tuple[str, ...]]]:
    """The rows: (label, factors on): every factor, each one off (its cost among the others), each one alone
    (its cost on the plain table), none."""
    from r1det.sim.shift import SHIFT_FACTORS

    rows = [("all factors", SHIFT_FACTORS)]
    rows += [(f"without {f}", tuple(x for x in SHIFT_FACTORS if x != f)) for f in SHIFT_FACTORS]
    rows += [(f"{f} only", (f,)) for f in SHIFT_FACTORS]
    rows.append(("plain table (none)", ()))
    return rows


SCENES = [label for label, _ in scenes()]


def row_key(label: str) -> str:
    """The short name of a row for ``--rows``: "all", "none", "-<factor>" (without it), "<factor>" (it alone)."""
    if label == SCENES[0]:
        return "all"
    if label.startswith("plain"):
        return "none"
    if label.startswith("without "):
        return "-" + label.removeprefix("without ")
    return label.removesuffix(" only")


def chosen_scenes(keys: tuple[str, ...]) -> list[tuple[str, tuple[str, ...]]]:
    """The rows of :func:`scenes` named by ``keys`` (every row when empty), "all factors" always first."""
    return [(label, f) for label, f in scenes() if not keys or label == SCENES[0] or row_key(label) in keys]


def _score_groups(detector, frames, groups: dict[int, list[str]]) -> tuple[dict[str, float], dict[str, float]]:
    """Per group and their mean: the mAP ranking every detection (as the VOC devkit does), and the mAP of the
    detections above the detector's threshold (what the bus carries)."""
    from r1det.bench.detector_eval import above, predict_online, score

    ranked = predict_online(detector, frames, "score views", -math.inf)
    cut = above(ranked, detector.config.score_threshold)
    of_group = {g: [i for i, f in enumerate(frames) if f.scene == g] for g in groups}
    out: tuple[dict[str, float], dict[str, float]] = ({}, {})
    for dets, m in zip((ranked, cut), out):
        for g, names in groups.items():
            idx = of_group[g]
            m[str(g)] = float(score([dets[i] for i in idx], [frames[i] for i in idx], names).map)
        m["mean"] = float(np.mean([m[str(g)] for g in groups]))
    return out


def proposal_recall(extractor, frames, iou: float = 0.5) -> float:
    """Share of the frames' ground-truth boxes that some test-mode proposal of ``extractor`` covers at IoU >=
    ``iou``: what any classifier on these proposals can find at most (nan for no box)."""
    import torch
    from torchvision.ops import box_iou

    hit = total = 0
    for f in frames:
        if len(f.labels) == 0:
            continue
        (props, _), = extractor.extract([f.image], "test")
        total += len(f.labels)
        if len(props):
            hit += int((box_iou(torch.as_tensor(f.boxes).float(), props.float()).max(1).values >= iou).sum())
    return hit / total if total else float("nan")


def run(config: ShiftBenchConfig, weights: Path) -> dict[str, Any]:
    """Run the benchmark; returns the JSON dictionary."""
    import torch

    from r1det.bench.detector import BenchFrames, learn_classes
    from r1det.bench.detector_cache import CachedExtractor
    from r1det.bench.detector_data import HandheldSpec, TableSpec, handheld_frames, table_frames
    from r1det.detection.offline.extractor import ExtractorConfig, FeatureExtractor
    from r1det.detection.online.config import OnlineDetectorConfig
    from r1det.sim import MOTIONS, SimConfig, Simulator

    t_start = time.perf_counter()
    load_before = os.getloadavg()
    torch.set_num_threads(config.threads)
    rows = chosen_scenes(config.rows)
    with Simulator(SimConfig(width=320, height=240, seed=config.seed)) as sim:
        test = sim.catalog.test
        names = [o.name for o in test]
        groups = {g: [i.name for i in members] for g, members in enumerate(sim.catalog.groups)}
        train = handheld_frames(sim, names, HandheldSpec(config.train_frames, MOTIONS, 1000 * config.seed + 1),
                                "render train (hand-held)")
        views = {label: table_frames(sim, TableSpec(tuple(groups), (config.arrangement,), config.views,
                                                    config.seed, shift), f"render {label}")
                 for label, shift in rows}
    render_s = time.perf_counter() - t_start
    online_cfg = OnlineDetectorConfig()
    cache = CachedExtractor(FeatureExtractor.from_weights(weights, ExtractorConfig()),
                            getattr(torch, online_cfg.storage_dtype))
    cache.precompute([f.image for f in train], "train", [torch.from_numpy(f.boxes) for f in train],
                     batch_size=online_cfg.extract_batch_size, desc="extract train features")
    everything = [f for label, _ in rows for f in views[label]]
    cache.precompute([f.image for f in everything], "test", batch_size=online_cfg.extract_batch_size,
                     desc="extract view features")
    detector, timing, _ = learn_classes(cache, BenchFrames(names, tuple(groups), train, [], [], render_s),
                                        online_cfg, eval_incremental=False)
    result_rows = {}
    for label, shift in rows:
        ranked, at_threshold = _score_groups(detector, views[label], groups)
        result_rows[label] = {"factors": list(shift), "views": len(views[label]), "map": ranked,
                              "map_at_threshold": at_threshold, "proposal_recall": proposal_recall(cache, views[label])}
    return {
        "benchmark": "shift",
        "config": {**dataclasses.asdict(config), "weights": str(weights), "objects": names,
                   "groups": {str(g): n for g, n in groups.items()}},
        "machine": {"cpu_count": os.cpu_count(), "torch_threads": torch.get_num_threads(),
                    "load_average_before": list(load_before), "load_average_after": list(os.getloadavg())},
        "rows": result_rows,
        "timing": {"render_s": render_s, "train_all_s": timing["train_all_s"],
                   "total_s": time.perf_counter() - t_start},
    }


def format_table(result: dict[str, Any]) -> str:
    """Markdown table: one row per scene, mAP per group (every detection ranked) and the mean, the mean's change
    from all factors, the mean of the detections above the detector's threshold, and the proposal recall."""
    groups = list(result["config"]["groups"])
    head = ("| scene | " + " | ".join(f"group {g}" for g in groups)
            + " | mean | change | mean above threshold | proposal recall |")
    lines = [head, "|" + "---|" * (len(groups) + 5)]
    base = result["rows"][SCENES[0]]["map"]["mean"]
    for label, row in result["rows"].items():
        m = row["map"]
        change = "" if label == SCENES[0] else f"{m['mean'] - base:+.3f}"
        cells = " | ".join(f"{m[g]:.3f}" for g in groups)
        cut = row.get("map_at_threshold", {}).get("mean", float("nan"))
        recall = row.get("proposal_recall", float("nan"))
        lines.append(f"| {label} | {cells} | **{m['mean']:.3f}** | {change} | {cut:.3f} | {recall:.3f} |")
    return "\n".join(lines)


def plot(result: dict[str, Any], path: Path) -> None:
    """Bar chart of the mean mAP per scene row (PNG), the paper's before-refinement band marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(result["rows"])
    means = [result["rows"][k]["map"]["mean"] for k in labels]
    fig, ax = plt.subplots(figsize=(8, 5.2))
    colours = ["#c54"] + ["#4a7" if k.startswith("without") else "#48c" for k in labels[1:-1]] + ["#888"]
    ax.barh(labels[::-1], means[::-1], color=colours[::-1])
    ax.axvspan(0.14, 0.58, color="#fd8", alpha=0.35, zorder=0, label="paper, before refinement (14-58 %)")
    ax.axvline(0.60, color="k", ls="--", lw=1, label="goal: at most 0.60 with all factors")
    for y, v in enumerate(means[::-1]):
        ax.text(v + 0.01, y, f"{v:.2f}", va="center", fontsize=8)
    ax.set_xlim(0, 1)
    ax.set_xlabel(f"mean mAP over the 5 groups, arrangement {result['config']['arrangement']}, before refinement")
    ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="r1det bench shift", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="short run: 40 hand-held frames per object, 8 views a group")
    p.add_argument("--seed", type=int, default=0, help="scene seed (default 0)")
    p.add_argument("--train-frames", type=int, default=None, help="hand-held training frames per object")
    p.add_argument("--views", type=int, default=None, help="head views per group and row")
    p.add_argument("--arrangement", default="A", choices=("A", "B"), help="table arrangement (default A)")
    p.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    p.add_argument("--rows", default=None, help="comma-separated rows to run besides all factors: none (the plain "
                   "table), -FACTOR (without it), FACTOR (it alone); default every row")
    p.add_argument("--weights", type=Path, default=None, help="off-line stage weights (default: the shipped ones)")
    p.add_argument("--json", type=Path, default=Path("bench_shift.json"), metavar="FILE",
                   help="write the results here (default bench_shift.json); the figure goes next to it")
    return p


def main(argv: list[str] | None = None) -> int:
    from r1det.detection.offline.extractor import shipped_weights_path

    p = _parser()
    a = p.parse_args(argv)
    overrides = {k: v for k, v in (("train_frames", a.train_frames), ("views", a.views)) if v is not None}
    try:
        rows = tuple(r.strip() for r in a.rows.split(",") if r.strip()) if a.rows else ()
        base = dict(seed=a.seed, arrangement=a.arrangement, threads=a.threads, rows=rows, **overrides)
        config = ShiftBenchConfig.quick(**base) if a.quick else ShiftBenchConfig(**base)
        weights = Path(a.weights) if a.weights is not None else shipped_weights_path()
    except (ValueError, FileNotFoundError) as exc:
        p.error(str(exc))
    if not weights.is_file():
        p.error(f"--weights {weights}: no such file")
    result = run(config, weights)
    figure = a.json.with_suffix(".png")
    result["plot"] = str(figure)
    a.json.parent.mkdir(parents=True, exist_ok=True)
    plot(result, figure)
    tmp = a.json.with_suffix(".tmp")
    tmp.write_text(json.dumps(result, indent=2))
    os.replace(tmp, a.json)
    print(f"r1det bench shift{' --quick' if a.quick else ''}: {config.train_frames} hand-held frames per object, "
          f"{config.views} views per group, arrangement {config.arrangement}, seed {config.seed}, load average "
          f"before {result['machine']['load_average_before'][0]:.1f}")
    print(format_table(result))
    print(f"total {result['timing']['total_s']:.0f} s; JSON {a.json}; figure {figure}")
    sys.stdout.flush()
    return 0
