"""Benchmark: time to add one class to the on-line detector (DESIGN.md §5 target: <= 3 s on 2 cores
for 150 frames x ~500 proposals of dimension ~1024), and time to score one image.

The off-line extractor is replaced by a benchmark fixture that returns precomputed synthetic features
(a class prototype near the object, a mixture of background prototypes elsewhere), so the numbers are
those of the on-line learning alone: dataset caching, negative sampling, Minibootstrap + FALKON, RLS.
Prints a table and writes JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import torch
from torchvision.ops import box_iou
from tqdm import tqdm

from r1det.detection.offline.normalization import FeatureNormalizer
from r1det.detection.online.detector import OnlineDetector

__all__ = ["main", "SyntheticExtractor"]


class SyntheticExtractor:
    """Benchmark fixture: features looked up by image identity, built from prototypes.

    Args:
        feature_dim: D. n_proposals: proposals per image. n_classes: object prototypes. seed: RNG seed.
        noise: per-dimension noise; larger keeps more hard negatives in Minibootstrap's cache.
    """

    def __init__(self, feature_dim: int, n_proposals: int, n_classes: int, seed: int, noise: float = 2.0) -> None:
        self.feature_dim = feature_dim
        self.n_proposals = n_proposals
        self.noise = noise
        self.normalizer: FeatureNormalizer | None = None
        self.gen = torch.Generator().manual_seed(seed)
        self.background = torch.randn(50, feature_dim, generator=self.gen).abs() * 2.0  # [50, D]
        self.prototypes = torch.randn(n_classes, feature_dim, generator=self.gen).abs() * 3.0  # [C, D]
        self._store: dict[int, tuple[torch.Tensor, torch.Tensor, int]] = {}

    def feature_of(self, cls: int, weight: torch.Tensor) -> torch.Tensor:
        """Mix the class prototype with background by weight [R] in [0, 1], plus noise -> [R, D]."""
        r = weight.shape[0]
        bg = self.background[torch.randint(0, 50, (r,), generator=self.gen)]
        noise = self.noise * torch.randn(r, self.feature_dim, generator=self.gen)
        return (weight[:, None] * self.prototypes[cls] + (1 - weight[:, None]) * bg + noise).relu()

    def make_frame(self, cls: int, size: tuple[int, int] = (320, 240)) -> tuple[np.ndarray, torch.Tensor]:
        """A dummy image and its GT box [4]; the fixture remembers the image's proposals and features."""
        w, h = size
        x = float(torch.randint(0, w - 80, (1,), generator=self.gen))
        y = float(torch.randint(0, h - 80, (1,), generator=self.gen))
        gt = torch.tensor([x, y, x + 60, y + 60])
        n_near = self.n_proposals // 10
        near = gt + 8 * torch.randn(n_near, 4, generator=self.gen)
        xy = torch.rand(self.n_proposals - n_near, 2, generator=self.gen) * torch.tensor([w - 60.0, h - 60.0])
        far = torch.cat([xy, xy + 20 + 40 * torch.rand(xy.shape[0], 2, generator=self.gen)], dim=1)
        props = torch.cat([near, far])
        props[:, 2:] = torch.maximum(props[:, 2:], props[:, :2] + 2)
        image = np.zeros((h, w, 3), np.uint8)
        self._store[id(image)] = (props, self.feature_of(cls, box_iou(props, gt[None])[:, 0]), cls)
        return image, gt

    def extract(self, images, mode="test", boxes=None):
        out = []
        for i, img in enumerate(images):
            props, feats, cls = self._store[id(img)]
            if boxes is not None:
                gt_feats = self.feature_of(cls, torch.ones(boxes[i].shape[0]))
                props, feats = torch.cat([boxes[i], props]), torch.cat([gt_feats, feats])
            out.append((props, feats))
        return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="r1det bench falkon", description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=150, help="frames per class")
    parser.add_argument("--proposals", type=int, default=500, help="proposals per frame")
    parser.add_argument("--dim", type=int, default=1024, help="feature dimension")
    parser.add_argument("--classes", type=int, default=2, help="classes trained one after the other")
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    parser.add_argument("--noise", type=float, default=2.0, help="feature noise (difficulty)")
    parser.add_argument("--repeats", type=int, default=3, help="retrainings timed per class (learning only)")
    parser.add_argument("--out", type=Path, default=Path("bench_online_train.json"), help="JSON output")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    ext = SyntheticExtractor(args.dim, args.proposals, args.classes, seed=0, noise=args.noise)
    data = {c: [ext.make_frame(c) for _ in range(args.frames)] for c in tqdm(range(args.classes), desc="synthesising")}
    ext.normalizer = FeatureNormalizer().fit(torch.cat([f for _, f in ext.extract([img for img, _ in data[0][:20]])]))
    detector = OnlineDetector(ext, None)
    rows = []
    for c in tqdm(range(args.classes), desc="training classes"):
        t0 = time.perf_counter()
        report = detector.train(f"class{c}", data[c])
        train_s = time.perf_counter() - t0
        learn = []
        for _ in range(args.repeats):  # from the cached dataset: the on-line learning alone
            t0 = time.perf_counter()
            detector.retrain([f"class{c}"])
            learn.append(time.perf_counter() - t0)
        rows.append({"class": f"class{c}", "train_s": train_s, "learn_min_s": min(learn),
                     "learn_median_s": float(np.median(learn)), "positives": report.n_positives,
                     "negatives": report.n_negatives, "final_cache": report.n_hard_negatives,
                     "batches": report.n_batches, "regression_samples": report.n_regression_samples})
    test_img, _ = ext.make_frame(0)
    ext.extract([test_img])  # warm-up
    t0 = time.perf_counter()
    n_rep = 5
    for _ in range(n_rep):
        dets = detector.predict(test_img)
    predict_s = (time.perf_counter() - t0) / n_rep
    print(f"{'class':<10}{'train (s)':>10}{'learn min':>10}{'learn med':>10}{'pos':>6}{'neg':>7}{'cache':>7}"
          f"{'batches':>8}{'rls':>6}")
    for r in rows:
        print(f"{r['class']:<10}{r['train_s']:>10.2f}{r['learn_min_s']:>10.2f}{r['learn_median_s']:>10.2f}{r['positives']:>6}"
              f"{r['negatives']:>7}{r['final_cache']:>7}{r['batches']:>8}{r['regression_samples']:>6}")
    print("train = extraction by the fixture + caching + learning; learn = retrain from the cached dataset")
    print(f"predict one image ({args.proposals} proposals, {args.classes} classes): {predict_s * 1000:.0f} ms, "
          f"{len(dets)} detections")
    result = {"frames": args.frames, "proposals": args.proposals, "dim": args.dim, "threads": args.threads,
              "noise": args.noise, "load_average_1min": os.getloadavg()[0],
              "classes": rows, "predict_s": predict_s}
    args.out.write_text(json.dumps(result, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
