"""Report figures: per-class AP of several models as a grouped bar chart with a table of values."""

from __future__ import annotations

import os
from collections.abc import Mapping

import matplotlib

matplotlib.use("Agg")  # headless: no display on the robot's or CI's machines
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["plot_map_table"]


def plot_map_table(results: Mapping[str, Mapping[str, float]], out_png: str | os.PathLike[str]) -> None:
    """Write a PNG with one group of bars per class (one bar per model) and a table of AP (%).

    Args:
        results: model name -> {class name -> AP in [0, 1]}, e.g. {"before": {...}, "after": {...}}.
            Classes missing from a model are shown as 0 and "-" in the table; mAP per model is the
            mean over the classes that model reports.
        out_png: output path (its folder must exist).
    """
    if not results:
        raise ValueError("results is expected to hold at least one model, got none")
    for model, aps in results.items():
        for cls, ap in aps.items():
            if not 0.0 <= float(ap) <= 1.0:
                raise ValueError(f"AP of {model!r}/{cls!r} is expected in [0, 1], got {ap!r}")
    classes = sorted({c for aps in results.values() for c in aps})
    models = list(results)
    width = 0.8 / len(models)
    fig_w = max(6.0, 0.6 * len(classes) * max(1, len(models) / 2) + 2)
    fig, (ax, ax_table) = plt.subplots(
        2, 1, figsize=(fig_w, 6.5), gridspec_kw={"height_ratios": [3, 1.4]}
    )
    for k, model in enumerate(models):
        aps = results[model]
        values = [100 * aps.get(c, 0.0) for c in classes]
        m = 100 * sum(aps.values()) / len(aps) if aps else 0.0
        ax.bar([i + (k - (len(models) - 1) / 2) * width for i in range(len(classes))], values, width,
               label=f"{model} (mAP {m:.1f}%)")
    ax.set_xticks(range(len(classes)), classes, rotation=45, ha="right")
    ax.set_ylabel("AP (%)")
    ax.set_ylim(0, 100)
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=min(len(models), 4), fontsize="small")
    ax.grid(axis="y", alpha=0.3)
    ax_table.axis("off")
    if classes:
        cells = [[f"{100 * results[m][c]:.1f}" if c in results[m] else "-" for c in classes] for m in models]
        table = ax_table.table(cellText=cells, rowLabels=models, colLabels=classes, loc="center")
        table.auto_set_font_size(False)
        table.set_fontsize(7)
    else:  # matplotlib cannot draw a table without columns
        ax_table.text(0.5, 0.5, "no classes evaluated", ha="center", va="center")
    fig.tight_layout()
    fig.savefig(out_png, dpi=120)
    plt.close(fig)
