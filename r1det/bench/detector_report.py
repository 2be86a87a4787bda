"""Report of ``r1det bench detector``: the issue's targets, the printed table and the PNG figure."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")  # headless machines: no display
import matplotlib.pyplot as plt  # noqa: E402

from r1det.bench.detector_baseline import TARGET_REACHED  # noqa: E402

__all__ = ["TARGETS", "speedup_verdict", "map_gap_target", "table_rows", "format_table", "plot_report"]

#: The issues' targets: the on-line detector's (issue 4), and ``map_gap``, how far FALKON's hand-held mAP may
#: stay below the best the fine-tuned baseline reaches within its budget (issue 15).
TARGETS = {"add_class_s": 3.0, "handheld_map": 0.80, "fps": 15.0, "speedup": 20.0, "map_gap": 0.03}


def map_gap_target(falkon_map: float, baseline: Mapping[str, Any]) -> dict[str, Any]:
    """The accuracy target: ``baseline["best_map"] - falkon_map <= TARGETS["map_gap"]``.

    Only a baseline that trained for its whole budget (or to its epoch cap) gives the best it reaches; one stopped
    at FALKON's mAP (``--baseline-until-falkon``) gives verdict "n/a" and ``pass`` False.
    """
    gap = float(baseline["best_map"]) - falkon_map
    verdict = "n/a" if baseline["stopped_because"] == TARGET_REACHED else \
        "pass" if gap <= TARGETS["map_gap"] else "fail"
    return {"value": gap, "target": f"<= {TARGETS['map_gap']}", "pass": verdict == "pass", "verdict": verdict}


def speedup_verdict(baseline_reach_s: float | None, baseline_miss_s: float, budget_s: float,
                    falkon_s: float) -> tuple[float, float, bool, str]:
    """Speed-up of FALKON over the fine-tuning baseline at equal mAP.

    The baseline is evaluated at discrete points, so the time it needs to reach FALKON's mAP lies in
    (``baseline_miss_s``, ``baseline_reach_s``]: the last evaluation below it and the first at or above it.

    Args:
        baseline_reach_s: training seconds of the first baseline evaluation with mAP >= FALKON's, or None if
            none within ``budget_s``. baseline_miss_s: training seconds of the last evaluation before it that
            was below. falkon_s: FALKON's training seconds.
    Returns:
        (ratio, ratio_low, is_lower_bound, verdict). Reached: ratio = reach / FALKON, ratio_low = miss / FALKON
        (the true ratio is in (ratio_low, ratio]). Not reached: ratio = ratio_low = budget / FALKON, a lower
        bound. Verdict: "pass" when even the low end is >= the target, "fail" when even the high end is below
        it, "n/a" when the evaluations are too coarse to tell (or a bound below the target proves nothing).
    """
    if falkon_s <= 0 or budget_s <= 0 or baseline_miss_s < 0:
        raise ValueError(f"expected positive times, got falkon {falkon_s} s, budget {budget_s} s, "
                         f"last miss {baseline_miss_s} s")
    target = TARGETS["speedup"]
    if baseline_reach_s is None:
        bound = max(budget_s, baseline_miss_s) / falkon_s
        return bound, bound, True, "pass" if bound >= target else "n/a"
    if baseline_miss_s > baseline_reach_s:
        raise ValueError(f"the last miss ({baseline_miss_s} s) must come before the reach ({baseline_reach_s} s)")
    high, low = baseline_reach_s / falkon_s, baseline_miss_s / falkon_s
    return high, low, False, "pass" if low >= target else "fail" if high < target else "n/a"


def _best_point(baseline: Mapping[str, Any]) -> Mapping[str, Any]:
    """The baseline's first evaluation with its best mAP."""
    return max(baseline["curve"], key=lambda p: (p["map"], -p["train_s"]))


def _pf(ok: bool) -> str:
    return "pass" if ok else "fail"


def table_rows(r: Mapping[str, Any]) -> list[tuple[str, str, str, str]]:
    """(measure, value, target, verdict) rows from the benchmark's JSON dictionary."""
    on, base, t = r["online"], r["baseline"], r["timing"]
    n_cls = r["config"]["n_objects"]
    sp = r["speedup"]
    reach = base["time_to_reach_falkon_map_s"]
    bound = "≥ " if sp["is_lower_bound"] else ""
    rows = [
        ("feature extraction, training frames",
         f"{t['extract_train_s']:.1f} s ({1000 * t['extract_train_per_frame_s']:.0f} ms/frame)", "", ""),
        ("add one class (median, cached features)", f"{t['add_class_median_s']:.2f} s",
         f"≤ {TARGETS['add_class_s']:g} s", _pf(t["add_class_median_s"] <= TARGETS["add_class_s"])),
        (f"train all {n_cls} classes (cached features)", f"{t['train_all_s']:.1f} s", "", ""),
        ("hand-held mAP (held-out frames)", f"{on['handheld_map']:.3f}", f"≥ {TARGETS['handheld_map']:.2f}",
         _pf(on["handheld_map"] >= TARGETS["handheld_map"])),
        (f"  same, every detection ranked (no cut at {on['score_threshold']:g})",
         f"{on['handheld_map_all_scores']:.3f}", "", ""),
        ("  best detection: right / bad box / wrong class / none",
         " / ".join(f"{100 * on['handheld_top1'][k]:.0f}%" for k in ("correct", "right_label_bad_box", "wrong_label",
                                                                    "no_detection")), "", ""),
        ("hand-held mAP, classes added one by one",
         "not measured" if on["handheld_map_incremental"] is None else f"{on['handheld_map_incremental']:.3f}", "", ""),
        ("table-top mAP A / B (before refinement)", f"{on['table_map_A']:.3f} / {on['table_map_B']:.3f}", "", ""),
        ("  A+B; every detection ranked", f"{on['table_map']:.3f}; {on['table_map_all_scores']:.3f}", "", ""),
        ("inference 320x240, end to end", f"{r['inference']['fps']:.1f} frames/s", f"≥ {TARGETS['fps']:g} frames/s",
         _pf(r["inference"]["fps"] >= TARGETS["fps"])),
        ("  frame time median / 90th percentile",
         f"{r['inference']['frame_ms_median']:.0f} / {r['inference']['frame_ms_p90']:.0f} ms", "", ""),
        ("  of which extractor / classifiers+NMS+RLS (medians)",
         f"{1000 * r['inference']['extract_s_per_frame']:.0f} / "
         f"{1000 * r['inference']['classify_nms_refine_s_per_frame']:.0f} ms/frame", "", ""),
        ("baseline best held-out mAP",
         f"{base['best_map']:.3f} at {_best_point(base)['train_s']:.0f} s (of {base['train_s']:.0f} s trained)",
         "", ""),
        ("  FALKON's mAP below it", f"{r['targets']['map_gap']['value']:+.3f}"
         + (" (baseline stopped at FALKON's mAP)" if base["stopped_because"] == TARGET_REACHED else ""),
         f"≤ {TARGETS['map_gap']:g}", r["targets"]["map_gap"]["verdict"]),
        ("baseline time to FALKON's mAP",
         "not reached" if reach is None else f"{base['last_miss_s']:.0f}-{reach:.0f} s (between evaluations)",
         f"budget {base['budget_s']:.0f} s", ""),
        ("speed-up baseline / FALKON training",
         f"{bound}{sp['ratio']:.1f}x" if sp["is_lower_bound"] else f"{sp['ratio_low']:.1f}-{sp['ratio']:.1f}x",
         f"≥ {TARGETS['speedup']:g}x at equal mAP", sp["verdict"]),
        ("speed-up incl. feature extraction", f"{bound}{sp['ratio_with_extraction']:.1f}x", "", ""),
    ]
    return rows


def format_table(rows: Sequence[tuple[str, str, str, str]]) -> str:
    """Fixed-width text table with a header."""
    head = ("measure", "value", "target", "pass/fail")
    widths = [max(len(str(row[i])) for row in [head, *rows]) for i in range(4)]
    line = "  ".join("-" * w for w in widths)
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return "\n".join([fmt.format(*head), line, *(fmt.format(*row) for row in rows)])


def plot_report(r: Mapping[str, Any], out_png: str | os.PathLike[str]) -> None:
    """PNG: per-class AP bars (hand-held and table-top) and the baseline's mAP against training time with
    the FALKON point (training only, and with feature extraction)."""
    on, base, t = r["online"], r["baseline"], r["timing"]
    fig, (ax_cls, ax_curve) = plt.subplots(2, 1, figsize=(max(8.0, 0.45 * len(on["handheld_ap"]) + 3), 9),
                                          gridspec_kw={"height_ratios": [1.1, 1]})
    classes = sorted(set(on["handheld_ap"]) | set(on["table_ap"]))
    x = range(len(classes))
    ax_cls.bar([i - 0.2 for i in x], [100 * on["handheld_ap"].get(c, 0.0) for c in classes], 0.4,
               label=f"hand-held, held-out (mAP {100 * on['handheld_map']:.1f}%)")
    ax_cls.bar([i + 0.2 for i in x], [100 * on["table_ap"].get(c, 0.0) for c in classes], 0.4,
               label=f"table-top A+B, before refinement (mAP {100 * on['table_map']:.1f}%)")
    ax_cls.set_xticks(list(x), classes, rotation=60, ha="right", fontsize=8)
    ax_cls.set_ylabel("AP (%)")
    ax_cls.set_ylim(0, 100)
    ax_cls.set_title("On-line detector (FALKON + Minibootstrap + RLS): AP per class")
    ax_cls.legend(fontsize="small")
    ax_cls.grid(axis="y", alpha=0.3)
    curve = base["curve"]
    ax_curve.plot([p["train_s"] for p in curve], [100 * p["map"] for p in curve], "o-",
                  label="Faster R-CNN fine-tuning (held-out hand-held)")
    ax_curve.plot([t["train_all_s"]], [100 * on["handheld_map"]], "r*", markersize=14, label="FALKON, training")
    ax_curve.plot([t["train_all_s"] + t["extract_train_s"]], [100 * on["handheld_map"]], "rs", markersize=8,
                  fillstyle="none", label="FALKON, training + feature extraction")
    ax_curve.axhline(100 * on["handheld_map"], color="r", lw=0.8, ls="--")
    ax_curve.axhline(100 * (base["best_map"] - TARGETS["map_gap"]), color="C0", lw=0.8, ls="-.",
                     label=f"baseline's best - {TARGETS['map_gap']:g} (FALKON's accuracy target)")
    ax_curve.axvline(base["budget_s"], color="0.5", lw=0.8, ls=":", label="baseline budget")
    ax_curve.set_xscale("log")
    ax_curve.set_xlabel("training time (s, this machine)")
    ax_curve.set_ylabel("hand-held mAP (%)")
    ax_curve.set_ylim(0, 100)
    ax_curve.legend(fontsize="small", loc="best")
    ax_curve.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
