"""``r1det bench blobber``: the automatic in-hand box extractor (closest depth blob) against ground truth.

The simulated person holds each of the 21 test objects (``Catalog.test``) through each of the five
iCubWorld-Transformations motions; every ``--stride`` steps the head camera renders a frame, and
``r1det.perception.blob.closest_blob`` gets the depth image only. Its box is compared with the
simulator's ground-truth box of the held object (from the segmentation render, visible pixels only; the
person's hand and arm are never part of it). The head stays at the scene's home pose (no gaze
tracking), so an object may leave the view partly: frames where it is not visible at all (no
ground-truth box) are left out and counted.

A frame is a success when the blob's box has IoU >= 0.7 with the ground truth; a frame without a blob
counts as a failure. Prints a per-object x per-motion table of that fraction, the detection rate, the
mean IoU (0 for a frame without a blob) and the time of ``closest_blob`` per frame, then
``targets: iou0.7_frac>=0.90 PASS/FAIL``. No Zenoh: the simulator library is used directly.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from typing import Any

import numpy as np

from r1det.boxes import pair_iou
from r1det.perception.blob import BlobConfig, closest_blob

IOU_THRESHOLD = 0.7
TARGET_FRAC = 0.90


def _stats(ious: list[float], found: int) -> dict[str, float]:
    """Frames, fraction with IoU >= 0.7, detection rate and mean IoU of one set of frames."""
    n = len(ious)
    if n == 0:
        return {"frames": 0, "found": 0, "iou0.7_frac": float("nan"), "detection_rate": float("nan"),
                "mean_iou": float("nan")}
    v = np.asarray(ious)
    return {"frames": n, "found": int(found), "iou0.7_frac": float((v >= IOU_THRESHOLD).mean()),
            "detection_rate": found / n, "mean_iou": float(v.mean())}


def _pool(cells: list[dict[str, Any]]) -> dict[str, float]:
    return _stats([v for c in cells for v in c["ious"]], sum(c["found"] for c in cells))


def run(frames: int, stride: int, seed: int, cfg: BlobConfig, width: int = 320, height: int = 240,
        noise_m: float = 0.0, keep_examples: bool = False, progress: bool = True) -> dict[str, Any]:
    """Render, extract and score; returns the results dict (see :func:`main` for its use)."""
    from tqdm import tqdm  # noqa: PLC0415

    from r1det.sim import MOTIONS, SimConfig, Simulator  # noqa: PLC0415

    rng = np.random.default_rng(seed)
    rows: dict[str, dict[str, dict[str, Any]]] = {}
    times: list[float] = []
    examples: list[dict[str, Any]] = []
    no_gt = 0
    with Simulator(SimConfig(width=width, height=height)) as sim:
        names = [inst.name for inst in sim.catalog.test]
        combos = [(n, m) for n in names for m in MOTIONS]
        bar = tqdm(combos, desc="bench blobber", unit="scene", disable=not progress, file=sys.stderr, mininterval=1.0)
        for name, motion in bar:
            bar.set_postfix_str(f"{name} {motion}", refresh=False)
            sim.scene_handheld(name, motion, seed=seed)
            ious: list[float] = []
            found = 0
            worst: dict[str, Any] | None = None
            for k in range(frames):
                if k:
                    for _ in range(stride):
                        sim.step()
                cam = sim.render(("head",)).cameras["head"]
                gt = next((g.box for g in cam.gt if g.label == name), None)
                if gt is None:
                    no_gt += 1
                    continue
                depth = cam.depth
                if noise_m > 0:
                    depth = np.where(depth > 0, depth + rng.normal(0, noise_m, depth.shape), 0).astype(np.float32)
                t0 = time.perf_counter()
                blob = closest_blob(depth, cfg)
                times.append(time.perf_counter() - t0)
                box = blob.box if blob is not None else None
                iou = pair_iou(box, gt)
                ious.append(iou)
                found += blob is not None
                if keep_examples:
                    ex = {"name": name, "motion": motion, "frame": k, "iou": iou, "gt": gt, "box": box}
                    if worst is None or iou < worst["iou"]:
                        worst = {**ex, "rgb": cam.rgb, "depth": cam.depth}
                    if motion == "mixed" and k == frames // 2:
                        examples.append({**ex, "kind": "typical", "rgb": cam.rgb, "depth": cam.depth})
            rows.setdefault(name, {})[motion] = {**_stats(ious, found), "ious": [round(v, 4) for v in ious]}
            if worst is not None:
                examples.append({**worst, "kind": "worst"})
    total = _pool([c for r in rows.values() for c in r.values()])
    per_motion = {m: _pool([rows[n][m] for n in rows]) for m in MOTIONS}
    per_object_total = {n: _pool(list(rows[n].values())) for n in rows}
    t_ms = np.asarray(times) * 1000
    return {
        "frames_per_scene": frames, "stride": stride, "seed": seed, "width": width, "height": height,
        "noise_m": noise_m, "blob_config": dataclasses.asdict(cfg), "no_gt_frames": no_gt,
        "objects": names, "motions": list(MOTIONS), "per_object": rows, "per_motion": per_motion,
        "per_object_total": per_object_total, "total": total,
        "closest_blob_ms": {"mean": float(t_ms.mean()), "p50": float(np.median(t_ms)),
                            "p95": float(np.percentile(t_ms, 95))} if len(t_ms) else {},
        "targets": {f"iou0.7_frac>={TARGET_FRAC:.2f}": total["iou0.7_frac"] >= TARGET_FRAC},
        "examples": examples,
    }


def format_table(res: dict[str, Any]) -> str:
    motions = res["motions"]
    head = f"{'object':<11}" + "".join(f"{m:>12}" for m in motions) + f"{'iou>=0.7':>10}{'found':>7}{'mIoU':>6}"
    lines = [f"fraction of frames with IoU >= {IOU_THRESHOLD} (no blob = failure), "
             f"{res['frames_per_scene']} frames per object and motion", head, "-" * len(head)]
    for name in res["objects"]:
        cells, o = res["per_object"][name], res["per_object_total"][name]
        lines.append(f"{name:<11}" + "".join(f"{cells[m]['iou0.7_frac']:>12.2f}" for m in motions)
                     + f"{o['iou0.7_frac']:>10.2f}{o['detection_rate']:>7.2f}{o['mean_iou']:>6.2f}")
    lines.append("-" * len(head))
    pm, tot = res["per_motion"], res["total"]
    lines.append(f"{'all':<11}" + "".join(f"{pm[m]['iou0.7_frac']:>12.2f}" for m in motions)
                 + f"{tot['iou0.7_frac']:>10.3f}{tot['detection_rate']:>7.3f}{tot['mean_iou']:>6.3f}")
    lines.append("")
    t = res["closest_blob_ms"]
    lines.append(f"frames: {tot['frames']} scored ({res['no_gt_frames']} without a visible object left out); "
                 f"IoU>=0.7: {tot['iou0.7_frac']:.3f}; detection rate: {tot['detection_rate']:.3f}; "
                 f"mean IoU: {tot['mean_iou']:.3f}")
    if t:
        lines.append(f"closest_blob at {res['width']}x{res['height']}: {t['mean']:.2f} ms mean, "
                     f"{t['p50']:.2f} ms median, {t['p95']:.2f} ms p95 per frame")
    lines.append("targets: " + ", ".join(f"{k} {'PASS' if v else 'FAIL'}" for k, v in res["targets"].items()))
    return "\n".join(lines)


def _example_tile(ex: dict[str, Any]) -> np.ndarray:
    import cv2  # noqa: PLC0415

    from r1det.sim.draw import colorize_depth  # noqa: PLC0415

    rgb = np.ascontiguousarray(ex["rgb"]).copy()
    dep = colorize_depth(ex["depth"], 0.3, 1.3)
    for img in (rgb, dep):
        g = [int(round(v)) for v in ex["gt"]]
        cv2.rectangle(img, (g[0], g[1]), (g[2] - 1, g[3] - 1), (0, 255, 0), 1)
        if ex["box"] is not None:
            b = [int(round(v)) for v in ex["box"]]
            cv2.rectangle(img, (b[0], b[1]), (b[2] - 1, b[3] - 1), (255, 0, 255), 1)
    return np.hstack([rgb, dep])


def write_png(res: dict[str, Any], path: str) -> None:
    """Bar chart of the per-object fraction (stacked by motion) and example frames (GT green, blob magenta)."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    names, motions = res["objects"], res["motions"]
    worst = sorted((e for e in res["examples"] if e["kind"] == "worst"), key=lambda e: e["iou"])[:4]
    typical = [e for e in res["examples"] if e["kind"] == "typical"]
    typical = typical[:: max(1, len(typical) // 4)][:4]
    shown = typical + worst
    n_ex_rows = (len(shown) + 1) // 2
    fig = plt.figure(figsize=(14, 4.2 + 2.3 * n_ex_rows))
    gs = fig.add_gridspec(1 + n_ex_rows, 2, height_ratios=[1.6] + [1.0] * n_ex_rows)
    ax = fig.add_subplot(gs[0, :])
    x = np.arange(len(names))
    w = 0.8 / len(motions)
    for j, m in enumerate(motions):
        ax.bar(x + (j - (len(motions) - 1) / 2) * w, [res["per_object"][n][m]["iou0.7_frac"] for n in names],
               w, label=m)
    ax.axhline(TARGET_FRAC, color="k", ls="--", lw=1, label=f"target {TARGET_FRAC:.2f}")
    ax.set_xticks(x, names, rotation=40, ha="right")
    ax.set_ylim(0, 1.05)
    ax.set_ylabel(f"frames with IoU ≥ {IOU_THRESHOLD}")
    tot = res["total"]
    ax.set_title(f"closest depth blob vs ground truth: {tot['iou0.7_frac']:.3f} of {tot['frames']} frames "
                 f"with IoU ≥ {IOU_THRESHOLD}, detection rate {tot['detection_rate']:.3f}, "
                 f"mean IoU {tot['mean_iou']:.3f}")
    ax.legend(ncol=6, fontsize=8, loc="lower left")
    for i, ex in enumerate(shown):
        a = fig.add_subplot(gs[1 + i // 2, i % 2])
        a.imshow(_example_tile(ex))
        a.set_axis_off()
        a.set_title(f"{ex['kind']}: {ex['name']} {ex['motion']} frame {ex['frame']}, IoU {ex['iou']:.2f} "
                    "(green GT, magenta blob)", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="r1det bench blobber", description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=40, help="frames per object and motion (default 40)")
    p.add_argument("--stride", type=int, default=3, help="simulation steps (1/30 s) between frames (default 3)")
    p.add_argument("--seed", type=int, default=0, help="scene seed: the person, motion phases and speeds (default 0)")
    p.add_argument("--size", default="320x240", help="image size WxH (default 320x240)")
    p.add_argument("--noise", type=float, default=0.0, metavar="M",
                   help="add Gaussian depth noise of this many metres (default 0: the simulator's clean depth)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a BlobConfig parameter (repeatable), e.g. --set depth_margin=0.12")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON")
    p.add_argument("--png", metavar="FILE", help="write a figure: per-object bars and example frames")
    a = p.parse_args(argv)
    if a.frames < 1 or a.stride < 1 or a.seed < 0 or a.noise < 0:
        p.error("--frames and --stride must be >= 1, --seed and --noise >= 0")
    try:
        w, h = (int(v) for v in a.size.lower().split("x"))
    except ValueError:
        p.error(f"bad --size {a.size!r}: expected WxH, e.g. 320x240")
    from r1det.config import build_config, config_to_dict, parse_overrides  # noqa: PLC0415

    try:
        cfg = build_config(BlobConfig, {**config_to_dict(BlobConfig()), **parse_overrides(a.set)})
    except (ValueError, TypeError, KeyError) as e:
        p.error(f"bad --set: {e}")
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    res = run(a.frames, a.stride, a.seed, cfg, w, h, noise_m=a.noise, keep_examples=bool(a.png))
    res["wall_s"] = time.perf_counter() - t0
    res["loadavg_before"], res["loadavg_after"] = load_before, os.getloadavg()
    res["machine"] = f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs"
    print(f"r1det blobber benchmark: closest depth blob (depth only) vs simulator ground truth; seed {a.seed}, "
          f"stride {a.stride} steps, {w}x{h}" + (f", depth noise {a.noise} m" if a.noise else ""))
    print("blob config: " + ", ".join(f"{k}={v}" for k, v in res["blob_config"].items()))
    print(f"machine: {res['machine']}; load average {load_before[0]:.2f} -> {res['loadavg_after'][0]:.2f}; "
          f"wall {res['wall_s']:.0f} s")
    print(format_table(res))
    if a.png:
        write_png(res, a.png)
        print(f"wrote {a.png}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({k: v for k, v in res.items() if k != "examples"}, f, indent=1)
        print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
