"""``r1det bench journal``: what journalling an annotation costs (the detector ``fsync``-s each one before it
counts it, so that a kill loses nothing it acknowledged; see :mod:`r1det.detection.service.journal`).

Appends ``--n`` annotations of ``--width`` x ``--height`` RGB frames (random pixels, ``--boxes`` boxes each)
to a journal in ``--dir`` (default: a temporary folder on the same disk as the detector's data directory),
timing each append (write + fsync), then reads the journal back as a restarted detector does. Prints a table
and writes JSON.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def run(n: int = 200, width: int = 320, height: int = 240, boxes: int = 3, folder: str | Path | None = None,
        seed: int = 0) -> dict[str, Any]:
    """Append ``n`` annotations, then read them back. Returns milliseconds per append (p50, p99, max, mean),
    bytes per record, the read-back time and the folder used."""
    from r1det.bus.config import data_home
    from r1det.detection.service.journal import AnnotationJournal, read_journal

    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    rng = np.random.default_rng(seed)
    frames = [rng.integers(0, 256, (height, width, 3), np.uint8) for _ in range(min(n, 16))]
    xy = rng.uniform(0, min(width, height) / 2, (boxes, 2)).astype(np.float32)
    box = np.concatenate([xy, xy + 40], axis=1)
    if folder is None:
        base = data_home()
        base.mkdir(parents=True, exist_ok=True)
        folder = base
    with tempfile.TemporaryDirectory(prefix="bench-journal-", dir=folder) as tmp:
        path = Path(tmp) / "refinement.journal"
        journal = AnnotationJournal(path)
        ms = []
        for i in range(n):
            t0 = time.perf_counter()
            journal.append(i, frames[i % len(frames)], box, ["mug"] * boxes, "bench")
            ms.append(1000 * (time.perf_counter() - t0))
        journal.close()
        size = path.stat().st_size
        t0 = time.perf_counter()
        contents = read_journal(path)
        read_s = time.perf_counter() - t0
    if len(contents.records) != n or contents.torn:
        raise RuntimeError(f"read back {len(contents.records)} of {n} records ({contents.torn} torn)")
    a = np.asarray(ms)
    return {"n": n, "frame": [width, height], "boxes": boxes, "folder": str(folder),
            "append_ms": {"p50": round(float(np.percentile(a, 50)), 3), "p99": round(float(np.percentile(a, 99)), 3),
                          "max": round(float(a.max()), 3), "mean": round(float(a.mean()), 3)},
            "record_bytes": round(size / n), "read_back_s": round(read_s, 3)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="r1det bench journal", description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, default=200, help="annotations appended (default 200: a refinement round)")
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--height", type=int, default=240)
    p.add_argument("--boxes", type=int, default=3, help="boxes per annotation")
    p.add_argument("--dir", help="where the journal is written (default: the data directory's disk)")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON")
    a = p.parse_args(argv)
    try:
        res = run(a.n, a.width, a.height, a.boxes, a.dir)
    except (ValueError, OSError, RuntimeError) as e:
        p.error(str(e))
    res["machine"] = f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs"
    ap = res["append_ms"]
    print(f"r1det journal benchmark: {res['n']} annotations of {a.width}x{a.height} frames, {a.boxes} boxes each, "
          f"in {res['folder']} ({res['machine']})")
    print("| append (write + fsync) p50 | p99 | max | mean | bytes per record | read back |")
    print("|---|---|---|---|---|---|")
    print(f"| {ap['p50']:.2f} ms | {ap['p99']:.2f} ms | {ap['max']:.2f} ms | {ap['mean']:.2f} ms | "
          f"{res['record_bytes']} | {res['read_back_s']:.2f} s |")
    if a.json:
        tmp = Path(a.json).with_suffix(".tmp")
        tmp.write_text(json.dumps(res, indent=1))
        os.replace(tmp, a.json)
    return 0
