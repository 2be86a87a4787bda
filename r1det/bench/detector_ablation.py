"""``r1det bench ablation``: hand-held and table-top mAP of the on-line detector as its speed settings vary.

The values docs/online_detection.md changed from DESIGN §5 (FALKON centres M, test proposals, RPN
pre-NMS, the dtype of the test-time kernel product) were chosen with this command: the benchmark's
frames (``r1det bench detector``'s scenes, ``--quick`` sizes or the full ones) are rendered once,
extracted once per pre-NMS value, and every combination of the other settings is trained and scored on
the cached features. Prints one row per combination and writes them as JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import sys
import time
from pathlib import Path

import torch

from r1det.bench.detector import DetectorBenchConfig, learn_classes, render_frames
from r1det.bench.detector_cache import CachedExtractor
from r1det.bench.detector_eval import predict_online, score
from r1det.detection.offline.extractor import ExtractorConfig, FeatureExtractor
from r1det.detection.online.config import OnlineDetectorConfig


class TopProposals:
    """An extractor view keeping the ``n`` best test-mode proposals (they come sorted by objectness)."""

    def __init__(self, inner: CachedExtractor, n: int) -> None:
        self.inner, self.n = inner, n
        self.feature_dim, self.normalizer = inner.feature_dim, inner.normalizer

    def extract(self, images, mode="test", boxes=None):
        out = self.inner.extract(images, mode, boxes)
        return [(p[: self.n], f[: self.n]) for p, f in out] if mode == "test" else out


def _ints(text: str) -> list[int]:
    return [int(v) for v in text.split(",")]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="r1det bench ablation", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="the quick benchmark's sizes (40 frames per object)")
    p.add_argument("--heldout-frames", type=int, default=None, help="held-out hand-held frames per object")
    p.add_argument("--centres", type=_ints, default=[1500, 500], help="FALKON centres M, comma-separated")
    p.add_argument("--proposals", type=_ints, default=[300, 100], help="test proposals per frame")
    p.add_argument("--pre-nms", type=_ints, default=[500], help="RPN pre-NMS proposals per level")
    p.add_argument("--kernel", default="float32,bfloat16", help="dtypes of the test-time kernel product")
    p.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    p.add_argument("--json", type=Path, default=Path("bench_ablation.json"))
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    sizes = {} if a.heldout_frames is None else {"heldout_frames": a.heldout_frames}
    sizes["threads"] = a.threads
    config = DetectorBenchConfig.quick(**sizes) if a.quick else DetectorBenchConfig(**sizes)
    frames = render_frames(config)
    base = OnlineDetectorConfig()
    rows = []
    # test features are extracted once with max(proposals) per frame: smaller counts are their prefixes
    for pre in a.pre_nms:
        extractor = FeatureExtractor.from_weights(config=ExtractorConfig(pre_nms_top_n=pre,
                                                                         test_proposals=max(a.proposals)))
        cache = CachedExtractor(extractor, getattr(torch, base.storage_dtype))
        cache.precompute([f.image for f in frames.train], "train", [torch.from_numpy(f.boxes) for f in frames.train],
                         batch_size=base.extract_batch_size, desc=f"extract train (pre-NMS {pre})")
        cache.precompute([f.image for f in frames.heldout + frames.table], "test",
                         batch_size=base.extract_batch_size, desc=f"extract held-out (pre-NMS {pre})")
        for m in a.centres:
            falkon = dataclasses.replace(base.minibootstrap.falkon, n_centres=m)
            online = dataclasses.replace(base, minibootstrap=dataclasses.replace(base.minibootstrap, falkon=falkon))
            detector, timing, _ = learn_classes(cache, frames, online, False)
            for n, kernel in itertools.product(a.proposals, a.kernel.split(",")):
                detector.extractor = TopProposals(cache, n)
                detector.config = dataclasses.replace(online, score_dtype=kernel)
                t0 = time.perf_counter()
                hand = score(predict_online(detector, frames.heldout, "hand-held"), frames.heldout, frames.names).map
                table = score(predict_online(detector, frames.table, "table-top"), frames.table, frames.names,
                              per_frame_gt_classes=True).map
                row = {"pre_nms": pre, "centres": m, "proposals": n, "kernel": kernel, "handheld_map": round(hand, 3),
                       "table_map": round(table, 3), "add_class_median_s": round(timing["add_class_median_s"], 2),
                       "score_s": round(time.perf_counter() - t0, 1)}
                rows.append(row)
                print(json.dumps(row), flush=True)
    a.json.write_text(json.dumps({"quick": a.quick, "train_frames": len(frames.train),
                                  "heldout_frames": len(frames.heldout), "rows": rows}, indent=2))
    print(f"\n{'pre-NMS':>7} {'M':>5} {'props':>5} {'kernel':>8} {'hand mAP':>8} {'table mAP':>9} {'add s':>5}")
    for r in rows:
        print(f"{r['pre_nms']:>7} {r['centres']:>5} {r['proposals']:>5} {r['kernel']:>8} {r['handheld_map']:>8.3f} "
              f"{r['table_map']:>9.3f} {r['add_class_median_s']:>5.2f}")
    print(f"JSON {a.json}")
    sys.stdout.flush()
    return 0
