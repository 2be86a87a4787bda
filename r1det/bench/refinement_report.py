"""The report of ``r1det bench refinement``: its tables (ours beside the paper's), and ``--report``'s markdown
page (``docs/paper.md``) with the command that made it, the machine, the tables and the figures."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from r1det.bench.refinement import GOALS, PAPER, VARIANT_TITLES
from r1det.detection.serialization import atomic_write_bytes

__all__ = ["NOTES", "format_tables", "goal_rows", "write_report"]

#: The line after which a report's hand-written notes (what was measured about a missed goal) begin; they are
#: carried over when the report is written again.
NOTES = "<!-- notes: written by hand, kept when the report is written again -->"


def format_tables(result: dict[str, Any]) -> str:
    """Markdown: the goals, the three tables (our means per group beside the paper's) and the baselines."""
    s, cfg = result["summary"], result["config"]
    groups = cfg["groups"]
    pct = lambda v: f"{100 * v:.1f}"  # noqa: E731
    lines = [f"Seeds {', '.join(map(str, cfg['seeds']))}; mean over them per group (paper's value in brackets).", "",
             "**Table I: arrangement A (the exploration's frames)**", "",
             "| group | before ref. mAP (%) | after ref. mAP (%) | manual annotations (images / boxes) |",
             "|---|---|---|---|"]
    w = s["weak"]
    for k, g in enumerate(groups):
        lines.append(f"| {g + 1} | {pct(s['before_A']['per_group'][k])} ({PAPER['before_A'][g]}) | "
                     f"{pct(w['after_A']['per_group'][k])} ({PAPER['after_A'][g]}) | "
                     f"{w['manual_images']['per_group'][k]:.1f} / {w['manual_boxes']['per_group'][k]:.1f} "
                     f"({PAPER['manual_images'][g]:g} / {PAPER['manual_boxes'][g]:g}) |")
    lines += ["", "**Table II: the weak supervision**", "",
              "| group | manual (images / boxes) | AL queries (images / boxes) | SSL images | tracker mAP (%) | "
              "pseudo-label mAP (%) |", "|---|---|---|---|---|---|"]
    for k, g in enumerate(groups):
        manual = f"{w['manual_images']['per_group'][k]:.1f} / {w['manual_boxes']['per_group'][k]:.1f}"
        lines.append(f"| {g + 1} | {manual} | "
                     f"{w['al_images']['per_group'][k]:.1f} / {w['al_boxes']['per_group'][k]:.1f} | "
                     f"{w['ssl_images']['per_group'][k]:.1f} | {pct(w['tracker_map']['per_group'][k])} "
                     f"({PAPER['tracker_map'][g]}) | {pct(w['pseudo_map']['per_group'][k])} |")
    causes = _summed(result, "handovers")
    if causes:
        lines += ["", "The tracker's hand-overs to the human, by cause (all seeds and groups): "
                  + ", ".join(f"{c} {n}" for c, n in causes.items()) + "."]
    fates = _summed(result, "tracker_errors")
    if fates:
        lines += ["", "The tracker's boxes against the truth (all seeds and groups; `label_errors`): "
                  + ", ".join(f"{c} {n}" for c, n in fates.items()) + "."]
    lines += ["", "**Table III: arrangement B, other view poses (generalisation)**", "",
              "| group | before ref. mAP (%) | after ref. mAP (%) |", "|---|---|---|"]
    for k, g in enumerate(groups):
        lines.append(f"| {g + 1} | {pct(s['before_B']['per_group'][k])} ({PAPER['before_B'][g]}) | "
                     f"{pct(w['after_B']['per_group'][k])} ({PAPER['after_B'][g]}) |")
    lines += ["", "**Baselines (same model before refinement, same frames)**", "",
              "| refinement | mAP A (%) | mAP B (%) | images used | of them manual |", "|---|---|---|---|---|",
              f"| {VARIANT_TITLES['none']} | {pct(s['before_A']['mean'])} | {pct(s['before_B']['mean'])} | 0 | 0 |"]
    for v in cfg["variants"]:
        r = s[v]
        manual = f"{r['manual_images']['mean']:.1f}" if "manual_images" in r else "all"
        lines.append(f"| {VARIANT_TITLES[v]} | {pct(r['after_A']['mean'])} ± {pct(r['after_A']['seed_std'])} | "
                     f"{pct(r['after_B']['mean'])} ± {pct(r['after_B']['seed_std'])} | {r['images']['mean']:.1f} | "
                     f"{manual} |")
    if "before_A_at_threshold" in s:
        lines += ["", "**The same, counting only the detections above the detector's threshold** (what the robot "
                  "shows and the selector sees; the tables above rank every detection, as VOC mAP does)", "",
                  "| refinement | mAP A (%) | mAP B (%) |", "|---|---|---|",
                  f"| {VARIANT_TITLES['none']} | {pct(s['before_A_at_threshold']['mean'])} | "
                  f"{pct(s['before_B_at_threshold']['mean'])} |"]
        lines += [f"| {VARIANT_TITLES[v]} | {pct(s[v]['after_A_at_threshold']['mean'])} | "
                  f"{pct(s[v]['after_B_at_threshold']['mean'])} |" for v in cfg["variants"]]
    lines += _found_lines(result)
    fits = [v for sd in result.get("seeds", {}).values() for v in sd["supervised"]["fit_s"].values()]
    lines += ["", "**Speed** (2 CPU cores; the service extracts features while frames arrive, so what is left after "
              "the last frame is the fit)", "", "| step | median | max | goal |", "|---|---|---|---|"]
    if fits:
        lines.append(f"| a class's fit after its last hand-held frame (s) | {np.median(fits):.2f} | {max(fits):.2f} | "
                     "<= 1 |")
    lines.append(f"| the update after an exploration (s), for {w['images']['mean']:.0f} images on average | "
                 f"{w['update_s']['mean']:.2f} (mean) | | <= 5 |")
    lines.append(f"| extracting those images' features, done during the exploration by the service (s) | "
                 f"{w['extract_s']['mean']:.2f} (mean) | | |")
    lines += ["", "**Goals** (means over the groups and seeds)", "", "| measure | paper | goal | measured | |",
              "|---|---|---|---|---|"]
    lines += [f"| {r['measure']} | {r['paper']} | {r['goal']} | {r['measured']} | {'pass' if r['ok'] else 'miss'} |"
              for r in goal_rows(result)]
    return "\n".join(lines)


def _found_lines(result: dict[str, Any]) -> list[str]:
    """How many of A's boxes each refinement finds at any score and above the threshold, beside how many the test
    proposals cover (empty for a JSON from before the count)."""
    groups = [gr for sd in result.get("seeds", {}).values() for gr in sd["groups"].values()]
    if not groups or any("proposal_recall_A" not in gr for gr in groups):
        return []
    recall = float(np.mean([gr["proposal_recall_A"] for gr in groups]))
    lines = ["", f"Of A's ground-truth boxes, {100 * recall:.1f} % have a test proposal at IoU 0.5 (before the box "
             "refiner moves it). Found by a detection of their label at IoU 0.5:", "",
             "| refinement | at any score (%) | above the threshold (%) |", "|---|---|---|"]
    for v in result["config"]["variants"]:
        rows = [gr[v] for gr in groups if "boxes_found_A" in gr.get(v, {})]
        if rows:
            any_score, cut = (100 * sum(r[k][0] for r in rows) / max(1, sum(r[k][1] for r in rows))
                              for k in ("boxes_found_A", "boxes_found_A_at_threshold"))
            lines.append(f"| {VARIANT_TITLES[v]} | {any_score:.1f} | {cut:.1f} |")
    return lines


def _summed(result: dict[str, Any], key: str) -> dict[str, int]:
    """The system's (the "weak" variant's) counts under ``key`` summed over seeds and groups ({} when the JSON
    predates them)."""
    rows = [gr["weak"][key] for sd in result.get("seeds", {}).values() for gr in sd["groups"].values()
            if key in gr["weak"]]
    keys = dict.fromkeys(c for r in rows for c in r)  # every cause any row has, in the order first seen
    return {c: sum(r.get(c, 0) for r in rows) for c in keys}


def goal_rows(result: dict[str, Any]) -> list[dict[str, Any]]:
    """The issue's goals against the means measured: measure, paper, goal, measured (as shown), ok, and
    ``short`` (how far a missed goal is, in the measure's units: percentage points or images)."""
    s = result["summary"]
    w = s["weak"]
    measured = {"before_A": s["before_A"]["mean"], "after_A": w["after_A"]["mean"],
                "manual_images": w["manual_images"]["mean"], "after_B": w["after_B"]["mean"],
                "tracker_map": w["tracker_map"]["mean"]}
    rows = []
    for key, (op, goal) in GOALS.items():
        m = measured[key]
        ok = bool(m <= goal if op == "<=" else m >= goal)
        scale = 1.0 if key == "manual_images" else 100.0
        rows.append({"measure": key, "paper": f"{float(np.mean(PAPER[key])):.1f}",
                     "goal": f"{op} {goal:g}" if scale == 1 else f"{op} {goal * scale:.1f}",
                     "measured": f"{m:.2f}" if scale == 1 else f"{m * scale:.1f}",
                     "ok": ok, "short": 0.0 if ok else abs(m - goal) * scale})
    return rows


def object_table(result: dict[str, Any]) -> str:
    """Markdown: AP (%) on arrangement A per object, before refinement and after each refinement, means over
    the seeds (objects are the catalog's of each seed, so with several seeds a row is one seed's object)."""
    variants = [v for v in result["config"]["variants"] if v != "paper_thresholds"]
    rows: dict[tuple[int, str], list[list[float]]] = {}
    for s in result["seeds"].values():
        for g, grp in s["groups"].items():
            for obj in grp["objects"]:
                vals = [grp.get("ap_before_A", {}).get(obj, float("nan"))]
                vals += [grp[v].get("ap_after_A", {}).get(obj, float("nan")) for v in variants]
                rows.setdefault((int(g), obj), []).append(vals)
    head = ["group", "object", "before"] + variants
    lines = ["**AP per object on arrangement A (%)**", "", "| " + " | ".join(head) + " |",
             "|" + "---|" * len(head)]
    for (g, obj), vals in sorted(rows.items()):
        mean = np.nanmean(np.array(vals, float), axis=0)
        lines.append(f"| {g + 1} | {obj} | " + " | ".join(f"{100 * v:.1f}" for v in mean) + " |")
    return "\n".join(lines)


def pose_table(result: dict[str, Any]) -> str:
    """Markdown: AP (%) on arrangement B per object with its resting pose on A and on B, before and after the
    system's refinement, and the mean after refinement of the objects whose B pose A never showed against
    the others (what refining on A can teach about B); empty for results without poses."""
    rows: list[str] = []
    new: list[float] = []
    same: list[float] = []
    for seed, s in result["seeds"].items():
        for g, grp in s["groups"].items():
            if "poses_A" not in grp or "poses_B" not in grp or "weak" not in grp:
                continue
            for obj in grp["objects"]:
                pa, pb = grp["poses_A"][obj], grp["poses_B"][obj]
                after = grp["weak"].get("ap_after_B", {}).get(obj, float("nan"))
                rows.append(f"| {seed} | {int(g) + 1} | {obj} | {pa} | {pb} | "
                            f"{100 * grp.get('ap_before_B', {}).get(obj, float('nan')):.1f} | {100 * after:.1f} |")
                (same if pa == pb else new).append(after)
    if not rows:
        return ""
    def mean(v: list[float]) -> str:
        return f"{100 * float(np.nanmean(v)):.1f} % over {len(v)}" if v else "none"
    return "\n".join(["**AP per object on arrangement B (%), with its pose on A and B**", "",
                      "| seed | group | object | pose on A | pose on B | before | after (system) |",
                      "|---|---|---|---|---|---|---|", *rows, "",
                      f"After refinement on A, the objects lying on B in a pose A did not show: {mean(new)}; "
                      f"in the pose they had on A: {mean(same)}."])


def write_report(result: dict[str, Any], path: Path, command: str, figures: dict[str, Path]) -> None:
    """The markdown report at ``path`` (atomically): how it was made, the tables, the figures (linked
    relative to ``path``) and the goals missed, by how much; then the notes of the report already at ``path``
    (what follows its :data:`NOTES` line), if it has any."""
    m = result["machine"]
    rel = {k: os.path.relpath(v, path.parent) for k, v in figures.items()}
    missed = [r for r in goal_rows(result) if not r["ok"]]
    lines = ["# The paper's experiment in simulation (Tables I-III)", "",
             "Made by", "", f"    {command}", "",
             f"on {m['cpu_count']} CPU cores, torch {m['torch']} ({m['torch_threads']} threads), "
             f"Python {m['python']}, load average {m['load_average_before'][0]:.1f} before and "
             f"{m['load_average_after'][0]:.1f} after; {result['total_s'] / 60:.0f} min in all"
             + (f", {m['jobs']} seeds at once in as many processes (the same results as one after the other; "
                "its seconds are a loaded machine's, for the speed goals see the quiet runs in "
                "`docs/refinement.md`). " if m.get("jobs", 1) > 1 else ". ") +
             "Protocol: `r1det/bench/refinement.py`'s docstring; the table's shift: `docs/sim.md`.", "",
             format_tables(result), ""]
    if missed:
        lines += ["**Goals missed**: " + "; ".join(f"{r['measure']} by {r['short']:.1f}" for r in missed) + ".", ""]
    lines += [object_table(result), ""]
    if poses := pose_table(result):
        lines += [poses, ""]
    titles = {"groups": "mAP per group before and after refinement (ours: bars; the paper's: black marks)",
              "manual": "mAP against the images a human annotated, one point per refinement",
              "examples": "The busiest frame of each group's A exploration and B tour, before and after (cf. the "
                          "paper's Fig. 4)"}
    for key, target in rel.items():
        lines += [f"![{titles.get(key, key)}]({target})", "", f"*{titles.get(key, key)}.*", ""]
    old = path.read_text() if path.is_file() else ""
    if NOTES in old:
        lines += [NOTES + old.split(NOTES, 1)[1].rstrip("\n"), ""]
    atomic_write_bytes(path, "\n".join(lines).encode())
