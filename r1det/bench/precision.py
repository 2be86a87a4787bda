"""``r1det bench precision``: the two large products of a detection frame in each dtype, timed in one sitting.

A frame's time beyond the trunk goes mostly to two matrix products: fc6/fc7 of the RoI head (100 RoIs x 6272
-> 1024 -> 1024) and the stacked kernel product of every class's FALKON centres (100 x 1024 against
21 x 500 x 1024). Which dtype they should run in depends on the CPU (``r1det.detection.precision``), so this
command times the extractor with each fc6/fc7 dtype and the kernel product with each dtype on the same
rendered frames, alternating dtype by dtype within each frame, so that a change of the machine's load
touches all of them alike. Prints medians and 90th percentiles and writes JSON.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from r1det.bench.detector import DetectorBenchConfig, render_frames
from r1det.detection.offline.extractor import ExtractorConfig, FeatureExtractor
from r1det.detection.online.falkon import Falkon, GaussianKernel
from r1det.detection.online.stacked_scorer import StackedScorer
from r1det.detection.precision import cpu_has_bf16_matmul, resolve_dtype
from r1det.detection.serialization import atomic_write_bytes


def fitted_classifiers(features: torch.Tensor, n_classes: int, centres: int, sigma: float,
                       seed: int = 0) -> list[Falkon]:
    """``n_classes`` FALKON classifiers with ``centres`` centres each, fitted on random labels of
    ``features`` Tensor[N, D] (normalised): the product's cost depends on the centres' count, not the labels."""
    gen = torch.Generator().manual_seed(seed)
    out = []
    for c in range(n_classes):
        idx = torch.randperm(features.shape[0], generator=gen)[: max(3 * centres, 1)]
        labels = torch.where(torch.rand(len(idx), generator=gen) < 0.3, 1.0, -1.0)
        out.append(Falkon(GaussianKernel(sigma), 1e-3, centres=centres, maxiter=10, seed=seed + c)
                   .fit(features[idx], labels))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="r1det bench precision", description=__doc__.splitlines()[0])
    p.add_argument("--dtypes", default="float32,int8" + (",bfloat16" if cpu_has_bf16_matmul() else ""),
                   help="dtypes to time, comma-separated (default float32,int8, and bfloat16 where the CPU "
                   "has bfloat16 units)")
    p.add_argument("--frames", type=int, default=120, help="timed frames (default 120)")
    p.add_argument("--objects", type=int, default=21, help="test objects whose frames are rendered (default 21)")
    p.add_argument("--classes", type=int, default=21, help="classes in the kernel product (default 21)")
    p.add_argument("--centres", type=int, default=500, help="FALKON centres per class (default 500)")
    p.add_argument("--weights", type=Path, default=None, help="off-line stage weights (default: the shipped ones)")
    p.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    p.add_argument("--json", type=Path, default=Path("bench_precision.json"))
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    dtypes = a.dtypes.split(",")
    for name in dtypes:
        resolve_dtype(name)  # an unknown or unavailable name fails before the rendering
    frames = render_frames(DetectorBenchConfig.quick(seed=7, n_objects=a.objects))  # a seed no judged run uses
    images = [f.image for f in (frames.heldout + frames.train)[: a.frames]]
    if len(images) < a.frames:
        raise SystemExit(f"only {len(images)} frames rendered, {a.frames} asked")
    extractors = {d: FeatureExtractor.from_weights(a.weights, ExtractorConfig(head_dtype=d)) for d in dtypes}
    exact = extractors.get("float32") or next(iter(extractors.values()))
    features = exact.normalizer(torch.cat([f for im in images[:40] for _, f in exact.extract([im], "test")]))
    classifiers = fitted_classifiers(features, a.classes, a.centres, sigma=15.0)
    scorers = {d: StackedScorer(classifiers, dtype=resolve_dtype(d)) for d in dtypes}
    for d in dtypes:  # warm-up: first calls allocate and pack
        for im in images[:5]:
            extractors[d].extract([im], "test")
            scorers[d](features[:100])
    times: dict[str, list[float]] = {f"{part} {d}": [] for part in ("extractor", "kernel") for d in dtypes}
    spare = max(features.shape[0] - 100, 1)
    for i, image in enumerate(tqdm(images, desc="time", unit="frame")):
        block = features[(100 * i) % spare:][:100]  # [<= 100, D]: one frame's proposals
        for d in dtypes:
            t0 = time.perf_counter()
            extractors[d].extract([image], "test")
            t1 = time.perf_counter()
            scorers[d](block)
            t2 = time.perf_counter()
            times[f"extractor {d}"].append(t1 - t0)
            times[f"kernel {d}"].append(t2 - t1)
    report = {k: {"median_ms": round(1000 * float(np.median(v)), 1),
                  "p90_ms": round(1000 * float(np.percentile(v, 90)), 1)} for k, v in times.items()}
    print(f"\n{'part':<22} {'median ms':>10} {'p90 ms':>8}   ({len(images)} frames, {a.classes} classes x "
          f"{a.centres} centres, {a.threads} threads)")
    for k, v in report.items():
        print(f"{k:<22} {v['median_ms']:>10.1f} {v['p90_ms']:>8.1f}")
    atomic_write_bytes(a.json, json.dumps({"frames": len(images), "classes": a.classes, "centres": a.centres,
                                           "threads": a.threads, "bf16_units": cpu_has_bf16_matmul(),
                                           "times": report}, indent=2).encode())
    print(f"JSON {a.json}")
    return 0
