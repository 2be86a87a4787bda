"""``r1det bench ablation``: hand-held and table-top mAP of the on-line detector as its settings vary.

The values docs/online_detection.md changed from DESIGN §5 (FALKON centres M, test proposals, RPN
pre-NMS, the dtype of the test-time kernel product) were chosen with this command: the benchmark's
frames (``r1det bench detector``'s scenes, ``--quick`` sizes or the full ones) are rendered once,
extracted once per pre-NMS value, and every combination of the other settings is trained and scored on
the cached features. ``--vary PATH=V1,V2`` adds any field of :class:`OnlineDetectorConfig` to the grid by
its dotted path (``minibootstrap.falkon.sigma=5,10,15``). To choose a setting without looking at the frames
that judge it, run on another ``--seed`` than ``r1det bench detector``'s: its held-out frames are then a
validation set. Prints one row per combination and writes them as JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import sys
import time
from pathlib import Path
from typing import Any

import torch

from r1det.bench.detector import DetectorBenchConfig, learn_classes, render_frames
from r1det.bench.detector_cache import CachedExtractor
from r1det.bench.detector_eval import predict_online, score
from r1det.config import parse_value, replace_setting
from r1det.detection.offline.extractor import ExtractorConfig, FeatureExtractor
from r1det.detection.online.config import OnlineDetectorConfig
from r1det.detection.serialization import atomic_write_bytes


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


def _vary(text: str) -> tuple[str, list[Any]]:
    """``"minibootstrap.falkon.sigma=5,10"`` -> ``("minibootstrap.falkon.sigma", [5, 10])``."""
    path, sep, values = text.partition("=")
    if not sep or not path.strip() or not values.strip():
        raise argparse.ArgumentTypeError(f"--vary expects PATH=V1,V2,..., got {text!r}")
    return path.strip(), [parse_value(v.strip()) for v in values.split(",")]


def replace_path(cfg: Any, path: str, value: Any) -> Any:
    """A copy of the nested frozen dataclass ``cfg`` with the field at dotted ``path`` set (checked as ``--set``)."""
    head, _, rest = path.partition(".")
    if not rest:
        return replace_setting(cfg, head, value)
    inner = getattr(cfg, head, None)
    if not dataclasses.is_dataclass(inner):
        raise ValueError(f"{head!r} of {type(cfg).__name__} is not a settings table (path {path!r})")
    return dataclasses.replace(cfg, **{head: replace_path(inner, rest, value)})


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="r1det bench ablation", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="the quick benchmark's sizes (40 frames per object)")
    p.add_argument("--seed", type=int, default=0, help="scene seed (default 0, bench detector's; another one "
                   "makes the held-out frames a validation set)")
    p.add_argument("--objects", type=int, default=21, help="the first N test objects (default 21)")
    p.add_argument("--train-frames", type=int, default=None, help="hand-held training frames per object")
    p.add_argument("--heldout-frames", type=int, default=None, help="held-out hand-held frames per object")
    p.add_argument("--centres", type=_ints, default=None, help="FALKON centres M, comma-separated (default "
                   "1500,500 unless --vary is given)")
    p.add_argument("--proposals", type=_ints, default=[300, 100], help="test proposals per frame")
    p.add_argument("--pre-nms", type=_ints, default=[500], help="RPN pre-NMS proposals per level")
    p.add_argument("--kernel", default=None, help="dtypes of the test-time kernel product (default "
                   "float32,bfloat16 unless --vary is given)")
    p.add_argument("--head", default="auto", help="dtypes of the extractor's fc6/fc7 products, comma-separated "
                   "(each one extracts the frames again; default auto)")
    p.add_argument("--vary", type=_vary, action="append", default=[], metavar="PATH=V1,V2",
                   help="a field of the on-line detector's settings and its values (repeatable), e.g. "
                   "minibootstrap.falkon.penalty=1e-3,1e-4")
    p.add_argument("--weights", type=Path, default=None, help="off-line stage weights (default: the shipped ones)")
    p.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    p.add_argument("--json", type=Path, default=Path("bench_ablation.json"))
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    sizes: dict[str, Any] = {"seed": a.seed, "n_objects": a.objects, "threads": a.threads}
    sizes.update({k: v for k, v in (("train_frames", a.train_frames), ("heldout_frames", a.heldout_frames))
                  if v is not None})
    config = DetectorBenchConfig.quick(**sizes) if a.quick else DetectorBenchConfig(**sizes)
    grid = list(a.vary)
    if a.centres is not None or not a.vary:
        grid.append(("minibootstrap.falkon.n_centres", a.centres or [1500, 500]))
    base = OnlineDetectorConfig()
    trained = [dict(zip([path for path, _ in grid], combo)) for combo in itertools.product(*[v for _, v in grid])]
    online_cfgs = []
    for combo in trained:
        cfg = base
        for path, value in combo.items():
            cfg = replace_path(cfg, path, value)
        online_cfgs.append(cfg)  # every combination checked before an hour of rendering
    kernels = (a.kernel or ("float32,bfloat16" if not a.vary else base.score_dtype)).split(",")
    frames = render_frames(config)
    rows = []
    # test features are extracted once with max(proposals) per frame: smaller counts are their prefixes
    head_dtypes = a.head.split(",")
    for head in head_dtypes:
        ExtractorConfig(head_dtype=head)  # every name checked before an hour of rendering
    for pre, head in itertools.product(a.pre_nms, head_dtypes):
        extractor = FeatureExtractor.from_weights(a.weights, config=ExtractorConfig(
            pre_nms_top_n=pre, test_proposals=max(a.proposals), head_dtype=head))
        cache = CachedExtractor(extractor, getattr(torch, base.storage_dtype))
        cache.precompute([f.image for f in frames.train], "train", [torch.from_numpy(f.boxes) for f in frames.train],
                         batch_size=base.extract_batch_size, desc=f"extract train (pre-NMS {pre}, head {head})")
        cache.precompute([f.image for f in frames.heldout + frames.table], "test",
                         batch_size=base.extract_batch_size, desc=f"extract held-out (pre-NMS {pre}, head {head})")
        for combo, online in zip(trained, online_cfgs):
            detector, timing, _ = learn_classes(cache, frames, online, False)
            for n, kernel in itertools.product(a.proposals, kernels):
                detector.extractor = TopProposals(cache, n)
                detector.config = dataclasses.replace(online, score_dtype=kernel)
                t0 = time.perf_counter()
                hand = score(predict_online(detector, frames.heldout, "hand-held"), frames.heldout, frames.names).map
                table = score(predict_online(detector, frames.table, "table-top"), frames.table, frames.names,
                              per_frame_gt_classes=True).map
                row = {"pre_nms": pre, "head": head, **combo, "proposals": n, "kernel": kernel,
                       "handheld_map": round(hand, 3), "table_map": round(table, 3),
                       "add_class_median_s": round(timing["add_class_median_s"], 2),
                       "train_all_s": round(timing["train_all_s"], 1), "score_s": round(time.perf_counter() - t0, 1)}
                rows.append(row)
                print(json.dumps(row), flush=True)
    atomic_write_bytes(a.json, json.dumps({"quick": a.quick, "seed": a.seed, "train_frames": len(frames.train),
                                           "heldout_frames": len(frames.heldout), "varied": [p for p, _ in grid],
                                           "rows": rows}, indent=2).encode())
    keys = ["pre_nms", "head", *[path for path, _ in grid], "proposals", "kernel"]
    heads = [k.rsplit(".", 1)[-1] for k in keys] + ["hand mAP", "table mAP", "add s", "retrain s"]
    print("\n" + " ".join(f"{h:>10}" for h in heads))
    for r in rows:
        cells = [str(r[k]) for k in keys] + [f"{r['handheld_map']:.3f}", f"{r['table_map']:.3f}",
                                             f"{r['add_class_median_s']:.2f}", f"{r['train_all_s']:.1f}"]
        print(" ".join(f"{c:>10}" for c in cells))
    print(f"JSON {a.json}")
    sys.stdout.flush()
    return 0
