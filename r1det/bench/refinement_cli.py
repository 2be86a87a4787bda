"""The command line of ``r1det bench refinement`` (the protocol: :mod:`r1det.bench.refinement`): options, the
in-process run with its JSON, tables, report and figures, and ``--live`` with its agreement table."""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

from r1det.bench import refinement as protocol
from r1det.bench.refinement import VARIANTS, RefinementBenchConfig, run
from r1det.config import build_config, parse_overrides
from r1det.detection.serialization import atomic_write_bytes
from r1det.refinement.tracking import TrackerConfig

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="r1det bench refinement", description=(protocol.__doc__ or "").split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true",
                   help="one seed, 40 frames per object, the system and full supervision")
    p.add_argument("--seeds", default=None, help="comma-separated seeds (default 0,1,2; --quick: 0)")
    p.add_argument("--groups", default=None, help="comma-separated test groups 0-4 (default all)")
    p.add_argument("--train-frames", type=int, default=None, help="hand-held frames per object")
    p.add_argument("--variants", default=None, help=f"comma-separated refinements among {','.join(VARIANTS)}")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default 2)")
    p.add_argument("--jobs", type=int, default=1,
                   help="run the seeds in this many processes at once (same results; seconds not comparable)")
    p.add_argument("--weights", type=Path, default=None, help="off-line stage weights (default: the shipped ones)")
    p.add_argument("--tracker", action="append", default=[], metavar="KEY=VALUE",
                   help="an annotation tracker setting (TrackerConfig), e.g. check_unseen=false; repeatable")
    p.add_argument("--json", type=Path, default=Path("bench_refinement.json"), metavar="FILE",
                   help="write the results here (default bench_refinement.json); the figures go next to it")
    p.add_argument("--report", type=Path, default=None, metavar="FILE",
                   help="write the markdown report here (e.g. docs/paper.md), its figures in img/ beside it")
    p.add_argument("--live", action="store_true",
                   help="Table I over the real processes and bus (the demo's manifest) instead of in one process")
    p.add_argument("--against", type=Path, default=None, metavar="FILE",
                   help="with --live: an in-process run's JSON to compare Table I with")
    return p


def _main_live(a: argparse.Namespace, cfg: RefinementBenchConfig) -> int:
    from r1det.bench.refinement_live import agreement, run_live

    t0 = time.perf_counter()
    live = run_live(cfg.seeds, cfg.groups)
    result: dict[str, Any] = {"benchmark": "refinement --live", "config": dataclasses.asdict(cfg), "seeds": live,
                              "total_s": time.perf_counter() - t0}
    if a.against is not None:
        result["agreement"] = rows = agreement(live, json.loads(a.against.read_text())["seeds"])
        print("| seed | group | before live / in-process | after live / in-process |\n|---|---|---|---|")
        for r in rows:
            print(f"| {r['seed']} | {int(r['group']) + 1} | "
                  f"{r['before_live']:.3f} / {r['before']:.3f} | {r['after_live']:.3f} / {r['after']:.3f} |")
    atomic_write_bytes(a.json, json.dumps(result, indent=2, default=str).encode())
    print(f"r1det bench refinement --live: seeds {cfg.seeds}, groups {cfg.groups}; {result['total_s']:.0f} s; "
          f"JSON {a.json}")
    return 0


def _ints(text: str, what: str) -> tuple[int, ...]:
    try:
        return tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise ValueError(f"--{what} expects comma-separated integers, got {text!r}") from None


def main(argv: list[str] | None = None) -> int:
    from r1det.detection.offline.extractor import shipped_weights_path

    p = _parser()
    a = p.parse_args(argv)
    try:
        given: dict[str, Any] = {}
        if a.seeds is not None:
            given["seeds"] = _ints(a.seeds, "seeds")
        if a.groups is not None:
            given["groups"] = _ints(a.groups, "groups")
        if a.variants is not None:
            given["variants"] = tuple(v.strip() for v in a.variants.split(",") if v.strip())
        for key in ("train_frames", "threads"):
            if getattr(a, key) is not None:
                given[key] = getattr(a, key)
        if a.tracker:
            given["tracker"] = build_config(TrackerConfig, parse_overrides(a.tracker))
        cfg = RefinementBenchConfig.quick(**given) if a.quick else RefinementBenchConfig(**given)
        weights = Path(a.weights) if a.weights is not None else shipped_weights_path()
    except (ValueError, FileNotFoundError) as exc:
        p.error(str(exc))
    if not weights.is_file():
        p.error(f"--weights {weights}: no such file")
    if a.jobs < 1:
        p.error(f"--jobs must be >= 1, got {a.jobs}")
    if a.against is not None and not a.live:
        p.error("--against compares a --live run with an in-process one; give --live too")
    if a.live:
        return _main_live(a, cfg)
    from r1det.bench.refinement_figures import plot_examples, plot_groups, plot_manual
    from r1det.bench.refinement_report import format_tables, write_report

    examples: list = []
    result = run(cfg, weights, examples, a.jobs)
    # figures beside the JSON, or in the report's img/ folder
    stem = (a.report.parent / "img" / a.report.stem) if a.report is not None else a.json.with_suffix("")
    figures = {k: stem.parent / f"{stem.name}_{k}.png" for k in ("groups", "manual", "examples")}
    result["figures"] = {k: str(v) for k, v in figures.items()}
    plot_groups(result, figures["groups"])
    plot_manual(result, figures["manual"])
    plot_examples(examples, figures["examples"])
    atomic_write_bytes(a.json, json.dumps(result, indent=2).encode())
    print(f"r1det bench refinement{' --quick' if a.quick else ''}: seeds {cfg.seeds}, groups {cfg.groups}, "
          f"{cfg.train_frames} hand-held frames per object; {result['total_s']:.0f} s")
    print(format_tables(result))
    if a.report is not None:
        command = "r1det bench refinement " + " ".join(argv if argv is not None else sys.argv[1:])
        write_report(result, a.report, command.strip(), figures)
        print(f"report {a.report}")
    print(f"JSON {a.json}; figures {', '.join(str(v) for v in figures.values())}")
    sys.stdout.flush()
    return 0
