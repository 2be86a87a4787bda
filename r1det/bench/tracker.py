"""``r1det bench tracker``: every OpenCV tracker of this build as the annotation tracker, on table-top sequences.

The sequences are rendered in-process with :class:`r1det.sim.Simulator`: a test group on the table
(``scene_table(group, arrangement)``) while the head and torso move smoothly through a few table views
(:data:`TABLE_VIEWS`, joint targets in radians, or any list of views: :func:`render_sequence` takes the
trajectory as data, so it can read the explorer's ``sim/exploration.toml`` later). Each frame keeps its
head-camera ground truth.

For each tracker the real :class:`~r1det.refinement.tracking.AnnotationTracker` runs on every frame, with
the simulation time as its clock, and is asked about every frame (the selector asked 134-200 of about 200
frames in the paper). The simulated human answers with the frame's true boxes whenever the tracker
sends the ask on (frame 0: no tracks yet; later: its quality check fired). Reported per tracker:

* **mAP** (VOC07, IoU 0.5, score 1 per box) of the boxes the tracker answered with, against the truth of
  those frames (the frames the human answered are not counted);
* **frames/s**: frames tracked per second of ``on_frame`` time, with the 4-5 objects of a group;
* **asks per 100 frames** by cause: how often the quality check fires (each is a human annotation).

Prints a table, writes JSON and ``docs/img/tracker_bench.png``.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from r1det.bus.messages import Annotation, AnnotationRequest, Image
from r1det.refinement.tracking import CAUSES, AnnotationTracker, TrackerConfig

#: table views (joint targets, radians): straight down at the table, left, right, near edge; each view
#: names every joint it moves so that the order of the views does not matter
TABLE_VIEWS: tuple[dict[str, float], ...] = (
    {"neck_pitch": 0.48, "neck_yaw": 0.0, "torso_yaw": 0.0, "torso_pitch": 0.0},
    {"neck_pitch": 0.56, "neck_yaw": 0.15, "torso_yaw": 0.08, "torso_pitch": 0.0},
    {"neck_pitch": 0.58, "neck_yaw": -0.15, "torso_yaw": -0.08, "torso_pitch": 0.0},
    {"neck_pitch": 0.42, "neck_yaw": 0.0, "torso_yaw": 0.0, "torso_pitch": 0.1},
)


@dataclass(frozen=True)
class TrackerBenchConfig:
    """Benchmark settings (defaults: the full run; ``--quick``: 2 groups, 3 views of 20 frames).

    Attributes:
        groups: test groups (0-4), one sequence each, arrangement ``arrangement``.
        views: how many of :data:`TABLE_VIEWS` each sequence visits, in order.
        frames_per_view: frames rendered while the robot moves to and rests at each view.
        rate_hz: frames per second (the detector scores at most 15 a second).
        algorithms: trackers to run (empty: every one this OpenCV build has).
        max_time: the tracker's ``max_time`` (seconds of simulated time).
    """

    groups: tuple[int, ...] = (0, 1, 2, 3, 4)
    arrangement: str = "A"
    views: int = 4
    frames_per_view: int = 30
    rate_hz: float = 15.0
    algorithms: tuple[str, ...] = ()
    max_time: float = 20.0

    def __post_init__(self) -> None:
        if not self.groups or any(not 0 <= g <= 4 for g in self.groups):
            raise ValueError(f"groups must be test groups 0..4, got {self.groups}")
        if not 1 <= self.views <= len(TABLE_VIEWS) or self.frames_per_view < 2:
            raise ValueError(f"views must be 1..{len(TABLE_VIEWS)} and frames_per_view >= 2")

    @classmethod
    def quick(cls, **kw: Any) -> TrackerBenchConfig:
        return cls(**{"groups": (0, 4), "views": 3, "frames_per_view": 20, **kw})


@dataclass
class Frame:
    """One rendered frame: RGB uint8 [H, W, 3], true boxes float32 [G, 4] xyxy pixels, labels, time (s)."""

    rgb: np.ndarray
    boxes: np.ndarray
    labels: list[str]
    stamp: float


@dataclass
class Result:
    """One tracker's numbers over every sequence."""

    algorithm: str
    frames: int = 0
    answered: int = 0
    track_s: float = 0.0
    objects: list[int] = field(default_factory=list)
    asks: dict[str, int] = field(default_factory=lambda: {c: 0 for c in CAUSES})
    dets: list[tuple[np.ndarray, np.ndarray, list[str]]] = field(default_factory=list)
    gts: list[tuple[np.ndarray, list[str]]] = field(default_factory=list)


def render_sequence(sim: Any, group: int, arrangement: str, views: Sequence[Mapping[str, float]],
                    frames_per_view: int) -> list[Frame]:
    """A table-top sequence: group ``group`` in ``arrangement``; for each view (joint targets in radians)
    the targets are set and ``frames_per_view`` frames are stepped and rendered (the actuators move the
    joints there smoothly). Returns the head camera's frames with their ground truth."""
    sim.scene_table(group, arrangement)
    out = []
    for view in views:
        sim.set_joint_targets(view)
        for _ in range(frames_per_view):
            sim.step()
            f = sim.render(("head",))
            cam = f.cameras["head"]
            out.append(Frame(cam.rgb, np.array([b.box for b in cam.gt], np.float32).reshape(-1, 4),
                             [b.label for b in cam.gt], f.stamp))
    return out


class _SimClock:
    """The simulation time (seconds) of the frame being tracked: the tracker's clock."""

    t = 0.0

    def __call__(self) -> float:
        return self.t


def run_tracker(algorithm: str, sequences: Sequence[Sequence[Frame]], max_time: float,
                tick: Callable[[], None] = lambda: None) -> Result:
    """The annotation tracker with ``algorithm`` on every sequence, asked about every frame, the human
    answering from the truth; ``tick`` is called after each frame (progress)."""
    res = Result(algorithm)
    for seq_frames in sequences:
        clock = _SimClock()
        tr = AnnotationTracker(TrackerConfig(algorithm=algorithm, max_time=max_time), clock=clock)
        tr.propagate()
        for t, fr in enumerate(seq_frames):
            clock.t = fr.stamp
            t0 = time.perf_counter()
            tr.on_frame(t, fr.rgb)
            res.track_s += time.perf_counter() - t0
            res.frames += 1
            res.objects.append(len(tr.tracks))
            image = Image.rgb(fr.rgb, seq=t, stamp=fr.stamp)
            out = tr.on_ask(AnnotationRequest(seq=t, stamp=fr.stamp, request_id=f"ws-{t}", image=image,
                                              reason="bench"))
            if out.annotations:
                a = out.annotations[0]
                res.answered += 1
                res.dets.append((a.boxes, np.ones(len(a.labels)), list(a.labels)))
                res.gts.append((fr.boxes, fr.labels))
            elif out.asks:
                res.asks[out.asks[0].reason] += 1
                reply = Annotation(request_id=f"ws-{t}", image_seq=t, boxes=fr.boxes, labels=fr.labels,
                                   annotator="teacher")
                t0 = time.perf_counter()
                tr.on_reply(reply)  # re-initialises the tracks (their init time counts as tracking)
                res.track_s += time.perf_counter() - t0
            tick()
    return res


def summarise(res: Result) -> dict[str, Any]:
    from r1det.eval.voc import evaluate_detections

    voc = evaluate_detections(res.dets, res.gts) if res.dets else None
    n_asks = sum(res.asks.values())
    return {"algorithm": res.algorithm, "frames": res.frames, "answered": res.answered,
            "propagated_frac": round(res.answered / max(1, res.frames), 4),
            "map": None if voc is None else round(voc.map, 4),
            "fps": round(res.frames / res.track_s, 1) if res.track_s > 0 else None,
            "mean_objects": round(float(np.mean(res.objects)), 2) if res.objects else 0.0,
            "asks": n_asks, "asks_per_100": round(100 * n_asks / max(1, res.frames), 2),
            "asks_per_100_by_cause": {c: round(100 * n / max(1, res.frames), 2) for c, n in res.asks.items()}}


def label_yield(row: Mapping[str, Any]) -> float:
    """The share of frames the tracker labels right by itself: propagated share x mAP of its boxes.

    Neither extreme scores well: a tracker that gives up whenever unsure (exact boxes, many human asks)
    and one that never gives up but drifts (few asks, wrong boxes) both label few frames right."""
    return float(row["propagated_frac"]) * float(row["map"] or 0.0)


def pick_default(rows: Sequence[Mapping[str, Any]], min_fps: float = 15.0) -> str:
    """The trade-off: among the trackers that keep up with the stream (``min_fps`` frames/s with the
    group's objects; all of them if none does), the one with the highest :func:`label_yield`; ties by
    fewer asks, then speed."""
    scored = [r for r in rows if r["map"] is not None]
    fast = [r for r in scored if (r["fps"] or 0) >= min_fps] or scored
    return str(max(fast, key=lambda r: (round(label_yield(r), 4), -r["asks_per_100"], r["fps"] or 0))["algorithm"])


def format_table(rows: Sequence[Mapping[str, Any]]) -> str:
    head = ["tracker", "mAP %", "propagated %", "labelled right %", "frames/s", "objects", "asks/100"]
    head += [f"{c}/100" for c in CAUSES]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["algorithm"], "-" if r["map"] is None else f"{100 * r['map']:.1f}",
                 f"{100 * r['propagated_frac']:.1f}", f"{100 * label_yield(r):.1f}", f"{r['fps']}",
                 f"{r['mean_objects']:.1f}", f"{r['asks_per_100']:.1f}"]
        cells += [f"{r['asks_per_100_by_cause'][c]:.1f}" for c in CAUSES]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_png(rows: Sequence[Mapping[str, Any]], path: str, title: str) -> None:
    """Three bar charts side by side: mAP, frames/s (log scale), asks per 100 frames stacked by cause."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    names = [r["algorithm"] for r in rows]
    x = np.arange(len(names))
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    axes[0].bar(x, [100 * (r["map"] or 0) for r in rows], color="tab:blue")
    axes[0].set_ylabel("mAP of the propagated boxes (%)")
    axes[0].set_ylim(0, 100)
    axes[1].bar(x, [r["fps"] or 0 for r in rows], color="tab:green")
    axes[1].axhline(15, color="k", ls="--", lw=1, label="15 frames/s (detector rate)")
    axes[1].set_yscale("log")
    axes[1].set_ylabel("frames/s with the group's objects")
    axes[1].legend(fontsize=8)
    bottom = np.zeros(len(rows))
    for c in CAUSES:
        v = np.array([r["asks_per_100_by_cause"][c] for r in rows])
        axes[2].bar(x, v, bottom=bottom, label=c)
        bottom += v
    axes[2].set_ylabel("human asks per 100 frames")
    axes[2].legend(fontsize=8)
    for ax in axes:
        ax.set_xticks(x, names, rotation=30, ha="right")
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def run(cfg: TrackerBenchConfig, progress: bool = True) -> dict[str, Any]:
    """Render the sequences, then run every tracker on them; ``progress``: bars on stderr."""
    from tqdm import tqdm

    from r1det.refinement.cvtrackers import available_algorithms
    from r1det.sim import Simulator
    from r1det.sim.config import SimConfig

    algorithms = list(cfg.algorithms) or available_algorithms()
    missing = [a for a in algorithms if a not in available_algorithms()]
    if missing:
        raise ValueError(f"not in this OpenCV build: {missing}; available: {available_algorithms()}")
    t0 = time.perf_counter()
    with Simulator(SimConfig(rate_hz=cfg.rate_hz)) as sim:
        sequences = [render_sequence(sim, g, cfg.arrangement, TABLE_VIEWS[:cfg.views], cfg.frames_per_view)
                     for g in tqdm(cfg.groups, desc="render table sequences", unit="group", disable=not progress,
                                   file=sys.stderr)]
    render_s = time.perf_counter() - t0
    rows = []
    n_frames = sum(len(s) for s in sequences)
    for a in algorithms:
        with tqdm(total=n_frames, desc=f"track {a}", unit="frame", disable=not progress, file=sys.stderr) as bar:
            rows.append(summarise(run_tracker(a, sequences, cfg.max_time, tick=bar.update)))
    return {"config": asdict(cfg), "views": list(TABLE_VIEWS[:cfg.views]), "render_s": round(render_s, 1),
            "gt_objects_mean": round(float(np.mean([len(f.labels) for s in sequences for f in s])), 2),
            "rows": rows, "default": pick_default(rows)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="r1det bench tracker", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="groups 0 and 4, 3 views of 20 frames (a few minutes)")
    p.add_argument("--groups", help="test groups, comma-separated (default 0,1,2,3,4)")
    p.add_argument("--algorithms", help="trackers, comma-separated (default: every one of this OpenCV build)")
    p.add_argument("--frames-per-view", type=int, help="frames per table view (default 30)")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON")
    p.add_argument("--png", metavar="FILE", default="docs/img/tracker_bench.png",
                   help="the figure (default docs/img/tracker_bench.png; '' for none)")
    a = p.parse_args(argv)
    given: dict[str, Any] = {}
    if a.groups:
        given["groups"] = tuple(int(g) for g in a.groups.split(","))
    if a.algorithms:
        given["algorithms"] = tuple(s.strip() for s in a.algorithms.split(","))
    if a.frames_per_view is not None:
        given["frames_per_view"] = a.frames_per_view
    try:
        cfg = TrackerBenchConfig.quick(**given) if a.quick else TrackerBenchConfig(**given)
    except (ValueError, TypeError) as e:
        p.error(str(e))
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    try:
        res = run(cfg)
    except ValueError as e:
        p.error(str(e))
    res["wall_s"] = round(time.perf_counter() - t0, 1)
    res["loadavg_before"], res["loadavg_after"] = load_before, os.getloadavg()
    res["machine"] = f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs"
    n = res["rows"][0]["frames"] if res["rows"] else 0
    print(f"r1det tracker benchmark: groups {list(cfg.groups)} arrangement {cfg.arrangement}, {cfg.views} views x "
          f"{cfg.frames_per_view} frames at {cfg.rate_hz:g} frames/s ({n} frames, {res['gt_objects_mean']} true "
          f"objects a frame); every frame asked, the human answers from the truth")
    print(f"machine: {res['machine']}; load average {load_before[0]:.2f} -> {res['loadavg_after'][0]:.2f}; "
          f"wall {res['wall_s']:.0f} s (rendering {res['render_s']:.0f} s)")
    print(format_table(res["rows"]))
    print(f"default (most frames labelled right, propagated x mAP, among those >= 15 frames/s): {res['default']}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=1)
        print(f"wrote {a.json}")
    if a.png:
        write_png(res["rows"], a.png, f"annotation tracker on {n} table-top frames (groups {list(cfg.groups)}); "
                                      f"default {res['default']}")
        print(f"wrote {a.png}")
    return 0
