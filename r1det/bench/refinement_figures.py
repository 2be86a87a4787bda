"""The figures of ``r1det bench refinement``: mAP per group before and after, mAP against the human's images,
and table-top frames with the detections before and after refinement (the paper's Fig. 4).

Each takes the benchmark's JSON dictionary (or the examples it kept) and writes one PNG atomically.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from r1det.bench.detector_eval import Dets, keep_labels

__all__ = ["Example", "plot_groups", "plot_manual", "plot_examples", "pick_frame"]

#: The paper's means (Table I and III) for the marks on the figures, percent.
PAPER_MEANS = {"manual_images": 4.0, "after_A": 88.9, "after_B": 69.9}


@dataclass
class Example:
    """One frame of a group's table with the detections of the model before and after refinement.

    Attributes:
        group: the test group (0-4). arrangement: "A" (an exploration frame) or "B" (a frame of the tour).
        image: uint8 [H, W, 3]. before, after: the detections (boxes xyxy pixels), already restricted to the
            group's objects (what the group is scored on).
    """

    group: int
    arrangement: str
    image: np.ndarray
    before: Dets
    after: Dets


def pick_frame(frames) -> int:
    """Index of the frame with the most ground-truth boxes (the earliest of those): the busiest view."""
    counts = [len(f.labels) for f in frames]
    return int(np.argmax(counts)) if counts else -1


def example(group: int, arrangement: str, frames, before: list[Dets], after: list[Dets],
            names: list[str]) -> Example | None:
    """The :class:`Example` of the busiest frame of ``frames`` (None without frames)."""
    k = pick_frame(frames)
    if k < 0:
        return None
    own = set(names)
    return Example(group, arrangement, frames[k].image, keep_labels(before[k], own), keep_labels(after[k], own))


def _save(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_groups(result: dict[str, Any], path: Path) -> None:
    """Before / after mAP per group on A and B (ours: bars, the paper's: black marks)."""
    from r1det.bench.refinement import PAPER

    plt = _pyplot()
    s, groups = result["summary"], result["config"]["groups"]
    x = np.arange(len(groups))
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    for ax, arr in zip(axes, "AB"):
        before = [100 * v for v in s[f"before_{arr}"]["per_group"]]
        after = [100 * v for v in s["weak"][f"after_{arr}"]["per_group"]]
        ax.bar(x - 0.2, before, 0.4, label="before refinement", color="#c54")
        ax.bar(x + 0.2, after, 0.4, label="after refinement", color="#4a7")
        ax.plot(x - 0.2, [PAPER[f"before_{arr}"][g] for g in groups], "k_", ms=14, mew=2, label="paper")
        ax.plot(x + 0.2, [PAPER[f"after_{arr}"][g] for g in groups], "k_", ms=14, mew=2)
        ax.set_xticks(x, [f"group {g + 1}" for g in groups])
        ax.set_title(f"arrangement {arr}" + (" (exploration frames)" if arr == "A" else " (other view poses)"))
        ax.set_ylim(0, 100)
    axes[0].set_ylabel("mAP (%)")
    # below the plots: inside, it hides a bar whatever corner it takes
    fig.legend(*axes[0].get_legend_handles_labels(), loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    _save(fig, path)


def manual_points(result: dict[str, Any]) -> list[tuple[str, float, float, float]]:
    """Per refinement (no refinement first): (title, human-annotated images, mAP A, mAP B), means over groups
    and seeds. Full supervision counts every frame of A's exploration as human-annotated."""
    from r1det.bench.refinement import VARIANT_TITLES

    s = result["summary"]
    out = [(VARIANT_TITLES["none"], 0.0, s["before_A"]["mean"], s["before_B"]["mean"])]
    for v in result["config"]["variants"]:
        r = s[v]
        manual = r["manual_images"]["mean"] if "manual_images" in r else r["images"]["mean"]
        out.append((VARIANT_TITLES[v], float(manual), r["after_A"]["mean"], r["after_B"]["mean"]))
    return out


def plot_manual(result: dict[str, Any], path: Path) -> None:
    """mAP on A and B against the number of images a human annotated, one point per refinement (log x)."""
    plt = _pyplot()
    points = manual_points(result)
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    markers = "osD^vP"
    for k, (title, manual, map_a, map_b) in enumerate(points):
        x = max(manual, 0.5)  # "none" at 0 on a log axis: drawn at 0.5, labelled 0
        ax.plot([x, x], [100 * map_b, 100 * map_a], color="#bbb", lw=1, zorder=1)
        ax.scatter([x], [100 * map_a], marker=markers[k % len(markers)], color="#26a", s=46, zorder=2,
                   label=f"{title}: {manual:.1f} images")
        ax.scatter([x], [100 * map_b], marker=markers[k % len(markers)], facecolors="none", edgecolors="#26a",
                   s=46, zorder=2)
    ax.scatter([PAPER_MEANS["manual_images"]], [PAPER_MEANS["after_A"]], marker="*", color="k", s=90,
               label="the paper (A filled, B open)", zorder=3)
    ax.scatter([PAPER_MEANS["manual_images"]], [PAPER_MEANS["after_B"]], marker="*", facecolors="none",
               edgecolors="k", s=90, zorder=3)
    ax.set_xscale("log")
    data: list[float] = []
    for d in sorted({round(max(p[1], 0.5), 1) for p in points}):  # a point's own tick, unless one is close
        if all(abs(np.log(d / k)) > 0.25 for k in data):           # (3.5 and 4, 187 and 201: the legend has both)
            data.append(d)
    # the round ticks, but none that would print over a point's own (e.g. 3 beside 2.6)
    ticks = sorted(set(data) | {t for t in (1, 3, 10, 30, 100, 300) if all(abs(np.log(t / d)) > 0.4 for d in data)})
    ax.set_xticks(ticks, ["0" if t == 0.5 else f"{t:g}" for t in ticks])
    ax.set_xlabel("images annotated by the human, per group (mean)")
    ax.set_ylabel("mAP (%): arrangement A filled, B open")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    _save(fig, path)


def plot_examples(examples: list[Example], path: Path) -> None:
    """A grid: one row per group, columns A before / A after / B before / B after, the detections drawn."""
    import cv2

    from r1det.drawing import caption_bar, draw_scored_boxes

    def drawn(img: np.ndarray, dets: Dets, caption: str) -> np.ndarray:
        return caption_bar(draw_scored_boxes(img, *dets), caption)

    by_group: dict[int, dict[str, Example]] = {}
    for ex in examples:
        by_group.setdefault(ex.group, {})[ex.arrangement] = ex
    if not by_group:
        return
    h, w = examples[0].image.shape[:2]
    blank = np.full((h + 22, w, 3), 255, np.uint8)
    rows = []
    for g in sorted(by_group):
        cells = []
        for arr in "AB":
            cell = by_group[g].get(arr)
            if cell is None:
                cells += [blank, blank]
                continue
            cells.append(drawn(cell.image, cell.before, f"group {g + 1}, {arr}: before refinement"))
            cells.append(drawn(cell.image, cell.after, f"group {g + 1}, {arr}: after refinement"))
        rows.append(np.concatenate([np.pad(c, ((2, 2), (2, 2), (0, 0)), constant_values=255) for c in cells], 1))
    grid = np.concatenate(rows, 0)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.png")
    if not cv2.imwrite(str(tmp), cv2.cvtColor(grid, cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write {tmp}")
    os.replace(tmp, path)
