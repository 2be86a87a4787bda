"""``r1det bench selector``: this detector's score distribution on the table top, to set the selector's thresholds.

The paper's thresholds (th_low 0.3, th_high 0.4, th_min 0.1) are on the scale of its detector's scores;
this detector's are FALKON scores (kernel ridge regression trained towards +1 / -1, kept when > 0). The
benchmark measures where they fall at the start of the refinement phase, in one process, deterministic:

1. Teaching: the objects of one test group, each from ``train_frames`` hand-held frames (the
   iCubWorld-Transformations motions, the simulator's true boxes, as ``r1det bench detector``), one
   ``OnlineDetector.train`` per object.
2. Table top: that group's arrangements (A and B) seen from a grid of head poses (``neck_pitch`` looking
   down at the table, several ``neck_yaw``; inside the R1's neck limits of :mod:`r1det.robot`); every view
   is scored by the detector (score threshold 0, as in the refinement stream).
3. Each predicted box is *right* when its IoU with a true box of its label is >= 0.5. The image score is
   the mean box score (the selector's scoring function). For each candidate (th_min, th_low, th_high):
   the fractions of images asked / self-labelled / skipped, and the precision of the self-labels (right
   boxes among the self-labelled ones, and images whose boxes are all right).

Prints the tables, writes JSON and a PNG histogram (image scores; box scores right and wrong).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

IOU_RIGHT = 0.5
#: candidate thresholds (th_min, th_low, th_high): the paper's first, then a sweep on this scale
CANDIDATES: tuple[tuple[float, float, float], ...] = (
    (0.1, 0.3, 0.4), (0.1, 0.3, 0.5), (0.1, 0.4, 0.6), (0.2, 0.3, 0.5),
    (0.1, 0.2, 0.3), (0.1, 0.25, 0.35), (0.1, 0.25, 0.4),
    (0.05, 0.2, 0.3), (0.05, 0.2, 0.35), (0.05, 0.25, 0.35), (0.05, 0.25, 0.4), (0.05, 0.3, 0.4),
    (0.02, 0.15, 0.3), (0.02, 0.2, 0.35),
)


@dataclass(frozen=True)
class SelectorBenchConfig:
    """Benchmark settings (defaults: the full run; ``--quick``: 16 teaching frames, a 3 x 3 pose grid).

    Attributes:
        group: the test group taught and shown on the table (0..4).
        train_frames: hand-held frames per object. train_seed: their scene seed.
        pitches_deg / yaws_deg: the head poses of the table views (degrees; positive pitch looks down,
            positive yaw left), every pitch with every yaw, in each arrangement.
        arrangements: table arrangements shown.
        width, height: image size. threads: torch CPU threads.
    """

    group: int = 0
    train_frames: int = 40
    train_seed: int = 1
    pitches_deg: tuple[float, ...] = (21.0, 25.0, 29.0, 33.0)
    yaws_deg: tuple[float, ...] = (-18.0, -12.0, -6.0, 0.0, 6.0, 12.0, 18.0)
    arrangements: tuple[str, ...] = ("A", "B")
    width: int = 320
    height: int = 240
    threads: int = 2

    def __post_init__(self) -> None:
        from r1det.robot import JOINT

        if not 0 <= self.group <= 4:
            raise ValueError(f"group must be 0..4, got {self.group}")
        if self.train_frames < 1 or self.threads < 1:
            raise ValueError("train_frames and threads must be >= 1")
        lo_p, hi_p = JOINT["neck_pitch"].limits
        lo_y, hi_y = JOINT["neck_yaw"].limits
        if not self.pitches_deg or not all(lo_p <= math.radians(p) <= hi_p for p in self.pitches_deg):
            raise ValueError(f"pitches_deg must lie in the neck's limits, got {self.pitches_deg}")
        if not self.yaws_deg or not all(lo_y <= math.radians(y) <= hi_y for y in self.yaws_deg):
            raise ValueError(f"yaws_deg must lie in the neck's limits, got {self.yaws_deg}")
        if not self.arrangements or any(a not in ("A", "B") for a in self.arrangements):
            raise ValueError(f"arrangements must be a non-empty subset of A, B, got {self.arrangements}")

    @classmethod
    def quick(cls, **overrides: Any) -> SelectorBenchConfig:
        """The ``--quick`` preset: 16 teaching frames per object, 3 pitches x 3 yaws per arrangement."""
        return cls(**{"train_frames": 16, "pitches_deg": (22.0, 27.0, 32.0), "yaws_deg": (-12.0, 0.0, 12.0),
                      **overrides})


def right_boxes(boxes: np.ndarray, labels: list[str], gt_boxes: np.ndarray, gt_labels: list[str]) -> np.ndarray:
    """Bool [K]: box k has IoU >= 0.5 with a true box of its label (boxes [K, 4], gt_boxes [G, 4] xyxy px)."""
    from r1det.boxes import iou

    if len(boxes) == 0 or len(gt_boxes) == 0:
        return np.zeros(len(boxes), bool)
    m = iou(boxes, gt_boxes)  # [K, G]
    same = np.asarray(labels)[:, None] == np.asarray(gt_labels)[None, :]
    return ((m >= IOU_RIGHT) & same).any(axis=1)


def table_views(sim, detector, cfg: SelectorBenchConfig, progress: bool = True) -> list[dict[str, Any]]:
    """Score every table view; one record per view: scores [K], right [K], labels, n_true, pose."""
    from tqdm import tqdm

    from r1det.bench.detector_data import TABLE_SETTLE_STEPS

    views = [(a, p, y) for a in cfg.arrangements for p in cfg.pitches_deg for y in cfg.yaws_deg]
    out: list[dict[str, Any]] = []
    current = None
    for arrangement, pitch, yaw in tqdm(views, desc="score table views", unit="view", disable=not progress,
                                        file=sys.stderr):
        if arrangement != current:
            sim.scene_table(cfg.group, arrangement)
            current = arrangement
        sim.set_joint_targets({"neck_pitch": math.radians(pitch), "neck_yaw": math.radians(yaw)})
        for _ in range(3 * TABLE_SETTLE_STEPS):
            sim.step()
        cam = sim.render(("head",)).cameras["head"]
        gt_boxes = np.array([g.box for g in cam.gt], np.float32).reshape(-1, 4)
        gt_labels = [g.label for g in cam.gt]
        dets = detector.predict(np.ascontiguousarray(cam.rgb))
        boxes, scores = dets.boxes.numpy(), dets.scores.numpy().astype(float)
        ok = right_boxes(boxes, list(dets.labels), gt_boxes, gt_labels)
        taught = [lab for lab in gt_labels if lab in detector.classes]
        out.append({"arrangement": arrangement, "pitch_deg": pitch, "yaw_deg": yaw,
                    "scores": [round(float(s), 4) for s in scores], "right": [bool(v) for v in ok],
                    "labels": list(dets.labels), "n_true": len(taught)})
    return out


def sweep(views: list[dict[str, Any]], candidates=CANDIDATES) -> list[dict[str, Any]]:
    """For each (th_min, th_low, th_high): fractions ask/self/skip (asks by cause) and self-label precision."""
    from r1det.refinement.selection import SelectorConfig, decide

    rows = []
    n = len(views)
    for th_min, th_low, th_high in candidates:
        cfg = SelectorConfig(th_low=th_low, th_high=th_high, th_min=th_min)
        counts = {"ask": 0, "self": 0, "skip": 0, "no_box": 0, "low_box": 0, "low_score": 0}
        self_boxes = self_right = self_images = self_images_right = 0
        for v in views:
            d = decide(v["scores"], cfg)
            counts[d.action] += 1
            if d.cause:
                counts[d.cause] += 1
            if d.action == "self":
                self_images += 1
                self_boxes += len(v["right"])
                self_right += sum(v["right"])
                self_images_right += all(v["right"])
        rows.append({"th_min": th_min, "th_low": th_low, "th_high": th_high,
                     **{k: c / n if n else 0.0 for k, c in counts.items()},
                     "self_images": self_images, "self_boxes": self_boxes,
                     "box_precision": self_right / self_boxes if self_boxes else float("nan"),
                     "image_precision": self_images_right / self_images if self_images else float("nan")})
    return rows


def teach(sim, detector, names: list[str], cfg: SelectorBenchConfig) -> dict[str, Any]:
    """Train one class per object from hand-held frames with true boxes."""
    from r1det.bench.detector_data import HandheldSpec, handheld_frames
    from r1det.sim import MOTIONS

    frames = handheld_frames(sim, names, HandheldSpec(cfg.train_frames, MOTIONS, cfg.train_seed))
    reports = {}
    for k, name in enumerate(names):
        reports[name] = dataclasses.asdict(detector.train(name, [(f.image, f.boxes) for f in frames if f.scene == k]))
    return reports


def run(cfg: SelectorBenchConfig, weights: str | None = None, progress: bool = True) -> dict[str, Any]:
    import torch

    from r1det.detection.offline.extractor import FeatureExtractor
    from r1det.detection.online.detector import OnlineDetector
    from r1det.sim import SimConfig, Simulator

    torch.set_num_threads(cfg.threads)
    detector = OnlineDetector(FeatureExtractor.from_weights(Path(weights) if weights else None))
    with Simulator(SimConfig(width=cfg.width, height=cfg.height)) as sim:
        names = [o.name for o in sim.catalog.groups[cfg.group]]
        t0 = time.perf_counter()
        reports = teach(sim, detector, names, cfg)
        teach_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        views = table_views(sim, detector, cfg, progress)
        score_s = time.perf_counter() - t0
    boxes = [(s, r) for v in views for s, r in zip(v["scores"], v["right"])]
    image_scores = [float(np.mean(v["scores"])) for v in views if v["scores"]]
    right = np.array([s for s, r in boxes if r])
    wrong = np.array([s for s, r in boxes if not r])

    def q(a: np.ndarray) -> dict[str, float]:
        if a.size == 0:
            return {}
        return {k: round(float(np.quantile(a, p)), 4) for k, p in (("p10", 0.1), ("p50", 0.5), ("p90", 0.9))} | {
            "min": round(float(a.min()), 4), "max": round(float(a.max()), 4), "n": int(a.size)}

    return {"benchmark": "selector", "config": dataclasses.asdict(cfg), "objects": names,
            "class_reports": reports, "views": views, "teach_s": round(teach_s, 1), "score_s": round(score_s, 1),
            "summary": {"views": len(views), "views_without_box": sum(1 for v in views if not v["scores"]),
                        "boxes": len(boxes), "right_boxes": int(right.size),
                        "true_objects": int(sum(v["n_true"] for v in views)),
                        "image_scores": q(np.asarray(image_scores)), "right_box_scores": q(right),
                        "wrong_box_scores": q(wrong)},
            "sweep": sweep(views)}


def plot(res: dict[str, Any], out_png: str | os.PathLike[str]) -> None:
    """Two histograms: image scores (mean box score) and box scores, right and wrong stacked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    views = res["views"]
    img = [float(np.mean(v["scores"])) for v in views if v["scores"]]
    right = [s for v in views for s, r in zip(v["scores"], v["right"]) if r]
    wrong = [s for v in views for s, r in zip(v["scores"], v["right"]) if not r]
    top = max([1.0, *img, *right, *wrong])
    bins = np.arange(0.0, top + 0.05, 0.05)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8))
    a1.hist(img, bins=bins, color="tab:blue")
    a1.set_title(f"image score (mean box score), {len(img)} views with boxes")
    a2.hist([right, wrong], bins=bins, stacked=True, color=["tab:green", "tab:red"],
            label=[f"right (IoU>={IOU_RIGHT}, same label): {len(right)}", f"wrong: {len(wrong)}"])
    a2.set_title("box scores")
    a2.legend(fontsize=8)
    for ax in (a1, a2):
        ax.set_xlabel("FALKON score")
        ax.set_ylabel("count")
    fig.suptitle(f"selector scores, group {res['config']['group']} table top ({', '.join(res['objects'])})",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(out_png, dpi=100)
    plt.close(fig)


def format_table(res: dict[str, Any]) -> str:
    s = res["summary"]

    def fq(d: dict[str, float]) -> str:
        return " ".join(f"{k}={v}" for k, v in d.items()) if d else "-"

    lines = [f"views {s['views']} ({s['views_without_box']} without any box), boxes {s['boxes']} "
             f"({s['right_boxes']} right), taught objects visible {s['true_objects']}",
             f"image scores:     {fq(s['image_scores'])}",
             f"right box scores: {fq(s['right_box_scores'])}",
             f"wrong box scores: {fq(s['wrong_box_scores'])}", ""]
    head = (f"{'th_min':>6}{'th_low':>7}{'th_high':>8}{'ask':>6}{'no_box':>7}{'low_box':>8}{'low_sc':>7}"
            f"{'self':>6}{'skip':>6}{'self_img':>9}{'box_prec':>9}{'img_prec':>9}")
    lines += [head, "-" * len(head)]
    for r in res["sweep"]:
        lines.append(f"{r['th_min']:>6g}{r['th_low']:>7g}{r['th_high']:>8g}{r['ask']:>6.2f}{r['no_box']:>7.2f}"
                     f"{r['low_box']:>8.2f}{r['low_score']:>7.2f}{r['self']:>6.2f}{r['skip']:>6.2f}"
                     f"{r['self_images']:>9}{r['box_precision']:>9.2f}{r['image_precision']:>9.2f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="r1det bench selector", description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="16 teaching frames per object, 3 x 3 head poses")
    p.add_argument("--group", type=int, help="test group 0..4 (default 0)")
    p.add_argument("--train-frames", type=int, help="hand-held frames per object (default 40)")
    p.add_argument("--arrangements", help="A, B or A,B (default A,B)")
    p.add_argument("--pitches", help="neck pitches of the table views, degrees, comma-separated (down > 0)")
    p.add_argument("--yaws", help="neck yaws of the table views, degrees, comma-separated (left > 0)")
    p.add_argument("--threads", type=int, help="torch CPU threads (default 2)")
    p.add_argument("--weights", help="off-line stage weights (default: the shipped ones)")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON")
    p.add_argument("--png", metavar="FILE", help="write the score histograms (e.g. docs/img/selector_scores.png)")
    a = p.parse_args(argv)
    given: dict[str, Any] = {k: v for k, v in {"group": a.group, "train_frames": a.train_frames,
                                              "threads": a.threads}.items() if v is not None}
    if a.arrangements:
        given["arrangements"] = tuple(x.strip() for x in a.arrangements.split(",") if x.strip())
    for opt, key in ((a.pitches, "pitches_deg"), (a.yaws, "yaws_deg")):
        if opt:
            try:
                given[key] = tuple(float(x) for x in opt.split(",") if x.strip())
            except ValueError:
                p.error(f"--{key.split('_')[0]} expects numbers separated by commas, got {opt!r}")
    try:
        cfg = SelectorBenchConfig.quick(**given) if a.quick else SelectorBenchConfig(**given)
    except (ValueError, TypeError) as e:
        p.error(str(e))
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    res = run(cfg, a.weights)
    res["wall_s"] = round(time.perf_counter() - t0, 1)
    res["loadavg_before"], res["loadavg_after"] = load_before, os.getloadavg()
    res["machine"] = f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs"
    print(f"r1det selector benchmark: group {cfg.group} ({', '.join(res['objects'])}) taught from "
          f"{cfg.train_frames} hand-held frames each; table {'/'.join(cfg.arrangements)} from pitch "
          f"{list(cfg.pitches_deg)} x yaw {list(cfg.yaws_deg)} degrees")
    print(f"machine: {res['machine']}; load average {load_before[0]:.2f} -> {res['loadavg_after'][0]:.2f}; "
          f"wall {res['wall_s']:.0f} s (teach {res['teach_s']:.0f} s, score {res['score_s']:.0f} s)")
    print(format_table(res))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=1)
        print(f"wrote {a.json}")
    if a.png:
        plot(res, a.png)
        print(f"wrote {a.png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
