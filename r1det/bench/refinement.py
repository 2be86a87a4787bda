"""``r1det bench refinement``: the paper's experiment (Tables I-III) on the simulated table, with baselines.

Per seed (the catalog's and the scenes'):

1. **Supervised phase** on the 21 test objects, as in the demo: each shown in hand (``mixed`` motion) while
   the gaze follows the depth blob, 150 frames collected with the blobber's boxes (not ground truth), one
   class trained after each (``r1det.bench.naming.teach``). This is the model *before refinement*.
2. Per test group: an **evaluation tour** of arrangement B along the explorer's trajectory with other view
   poses (each step moved by up to 6 degrees and 4 cm, seeded), scored by the model before refinement.
3. The **refinement phase** on arrangement A (:func:`r1det.bench.refinement_loop.explore`: explorer,
   selector, tracker, simulated teacher, in simulated time), then the update (``OnlineDetector.refine``)
   and the model after refinement scored on A's exploration frames (Table I) and on B's tour (Table III).
   Table II counts the manual annotations (images, boxes), the selector's asks (images, and the true
   boxes in them), its self-labels, and scores the tracker's boxes and all pseudo-labels against ground
   truth as detections (VOC07 mAP, score 1).
4. **Baselines**, each from the same model before refinement and scored on the same frames: no refinement;
   active learning alone (every ask to the human, no tracker, no self-labels: the paper's prior work);
   self-supervision alone (self-labels only); the paper's selector thresholds (0.3 / 0.4 / 0.1) against
   this project's defaults; full supervision of A's exploration frames with ground truth (the upper bound).

A group is scored on its own objects (VOC07 mAP at IoU 0.5; detections of other groups' objects are left
out; distractors have no box, so a detection on one is a false positive). The mAP ranks every detection
(at most 100 per frame after NMS), as the VOC devkit does with what a detector submits: a score cut costs
recall, and under the 11-point AP a class whose recall stops short of 1 loses 1/11 at once. The mAP of the
detections above the detector's threshold (what the robot shows and the selector sees) is kept beside it
(``*_at_threshold``). Writes JSON, prints the tables and with ``--report`` writes the markdown report and its
PNG figures (the command line: :mod:`r1det.bench.refinement_cli`).
"""
from __future__ import annotations

import dataclasses
import math
import os
import platform
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from r1det.refinement.tracking import TrackerConfig

__all__ = ["RefinementBenchConfig", "VARIANTS", "run", "summarise"]

#: The paper's numbers (Tables I-III), per group 1-5 and the mean (percent).
PAPER: dict[str, list[float]] = {
    "before_A": [14.2, 58.2, 38.9, 40.2, 50.2], "after_A": [78.3, 95.1, 90.2, 88.6, 92.4],
    "manual_images": [5.0, 3.0, 4.0, 3.0, 5.0], "manual_boxes": [13.0, 10.0, 10.0, 10.0, 11.0],
    "before_B": [11.5, 45.1, 35.2, 44.0, 39.3], "after_B": [64.6, 78.2, 68.4, 72.7, 65.7],
    "tracker_map": [91.0, 98.5, 90.4, 93.3, 88.6],
}
#: The issue's goals (means over the groups and seeds).
GOALS = {"before_A": ("<=", 0.60), "after_A": (">=", 0.90), "manual_images": ("<=", 3.0),
         "after_B": (">=", 0.80), "tracker_map": (">=", 0.95)}

#: The refinement variants: name -> (wiring, selector thresholds or None for the defaults).
VARIANTS = ("weak", "paper_thresholds", "al_only", "ssl_only", "full")
VARIANT_TITLES = {"none": "no refinement", "weak": "weak supervision (this system)",
                  "paper_thresholds": "weak supervision, paper's thresholds 0.3/0.4/0.1",
                  "al_only": "active learning alone (human for every ask)", "ssl_only": "self-supervision alone",
                  "full": "full supervision of A's frames (upper bound)"}


@dataclass(frozen=True)
class RefinementBenchConfig:
    """Settings (defaults: the full run; :meth:`quick` the short one).

    Attributes:
        seeds: catalog and scene seeds (one supervised phase each).
        groups: test groups (0-4).
        train_frames: hand-held frames collected per object in the supervised phase.
        score_every: the detector scores one simulated frame in this many (30 frames/s).
        variants: the refinements run besides "none" (:data:`VARIANTS`).
        view_jitter_deg: how far the evaluation tour's poses move from the trajectory's.
        threads: torch CPU threads.
        tracker: the annotation tracker's settings in every exploration (``--tracker KEY=VALUE``).
    """

    seeds: tuple[int, ...] = (0, 1, 2)
    groups: tuple[int, ...] = (0, 1, 2, 3, 4)
    train_frames: int = 150
    score_every: int = 5
    variants: tuple[str, ...] = VARIANTS
    view_jitter_deg: float = 6.0
    threads: int = 2
    tracker: TrackerConfig = field(default_factory=TrackerConfig)

    def __post_init__(self) -> None:
        if not self.seeds or min(self.seeds) < 0:
            raise ValueError(f"seeds must be non-negative, at least one; got {self.seeds}")
        if not self.groups or not set(self.groups) <= set(range(5)):
            raise ValueError(f"groups must be within 0-4; got {self.groups}")
        if "weak" not in self.variants or not set(self.variants) <= set(VARIANTS):
            raise ValueError(f"variants must include 'weak' and be among {VARIANTS}; got {self.variants}")
        if self.train_frames < 1 or self.score_every < 1 or self.threads < 1:
            raise ValueError("train_frames, score_every and threads must be >= 1")
        # "weak" first: its exploration's frames are every variant's test set
        object.__setattr__(self, "variants", tuple(v for v in VARIANTS if v in self.variants))

    @classmethod
    def quick(cls, **overrides: Any) -> RefinementBenchConfig:
        """The ``--quick`` preset: one seed, 40 hand-held frames per object, the system and full supervision."""
        return cls(**{"seeds": (0,), "train_frames": 40, "variants": ("weak", "full"), **overrides})


def _map(dets, frames, names) -> float:
    return _voc(dets, frames, names)[0]


def _voc(dets, frames, names) -> tuple[float, dict[str, float]]:
    """VOC07 mAP and AP per object of ``dets`` on ``frames`` over ``names`` (nan and {} for no frames)."""
    from r1det.bench.detector_eval import score

    if not frames:
        return float("nan"), {}
    r = score(dets, frames, names)
    return float(r.map), {str(k): float(v) for k, v in r.ap_per_class.items()}


def _poses(sim, names) -> dict[str, str]:
    """The resting pose of each of ``names`` in the simulator's current table scene ("upright", "side", ...)."""
    return {n: sim.scene.poses[n] for n in names}


def _label_map(labelled, frames_by_seq, names, annotators) -> float:
    """VOC07 mAP of the annotations of ``annotators`` as detections (score 1) against their frames' truth."""
    chosen = _chosen(labelled, frames_by_seq, annotators)
    dets = [(lab.boxes, np.ones(len(lab.labels), np.float32), list(lab.labels)) for lab in chosen]
    return _map(dets, [frames_by_seq[lab.seq] for lab in chosen], names)


def _label_errors(labelled, frames_by_seq, names, annotators) -> dict[str, int]:
    """:func:`r1det.bench.detector_eval.label_errors` of the annotations of ``annotators``."""
    from r1det.bench.detector_eval import label_errors

    chosen = _chosen(labelled, frames_by_seq, annotators)
    return label_errors([(lab.boxes, list(lab.labels)) for lab in chosen], [frames_by_seq[lab.seq] for lab in chosen],
                        names)


def _chosen(labelled, frames_by_seq, annotators) -> list:
    return [lab for lab in labelled.values() if lab.annotator in annotators and lab.seq in frames_by_seq]


class _Snapshot:
    """The model before refinement, saved once and put back before each variant (classifiers and dataset)."""

    def __init__(self, detector, folder: Path) -> None:
        self.detector, self.model, self.dataset = detector, folder / "model.pt", folder / "dataset.pt"
        detector.save_model(self.model)
        detector.save_dataset(self.dataset)

    def restore(self) -> None:
        self.detector.load_dataset(self.dataset)
        self.detector.load_model(self.model)


def _supervised(sim, detector, cfg: RefinementBenchConfig) -> dict[str, Any]:
    from r1det.bench.naming import NamingBenchConfig, _pose, teach
    from r1det.detection.service.config import DetectorServiceConfig
    from r1det.perception.gaze import GazeConfig

    ncfg = NamingBenchConfig(train_frames=cfg.train_frames)
    scfg = DetectorServiceConfig()
    gaze = GazeConfig(width=sim.config.width, height=sim.config.height)
    home = None
    per = {}
    t0 = time.perf_counter()
    for k, inst in enumerate(sim.catalog.test):
        per[inst.name] = teach(sim, detector, inst.name, ncfg.teach_seed + k, home, ncfg, scfg, gaze)
        if home is None:
            home = _pose(sim.scene.home)
        print(f"  taught {inst.name}: {per[inst.name]['samples']} samples, learned {per[inst.name]['learned']}",
              file=sys.stderr)
    ious = [v for r in per.values() for v in r["ious"]]
    return {"seconds": time.perf_counter() - t0, "learned": sum(r["learned"] for r in per.values()),
            "blob_iou_mean": float(np.mean(ious)) if ious else float("nan"),
            "blob_iou0.7_frac": float(np.mean(np.asarray(ious) >= 0.7)) if ious else float("nan"),
            "train_s": {n: r["train_s"] for n, r in per.items()},
            "fit_s": {n: r["fit_s"] for n, r in per.items()},
            "collect_s": {n: r["collect_s"] for n, r in per.items()}}


def _group(sim, detector, snap: _Snapshot, g: int, cfg: RefinementBenchConfig, seed: int,
           examples: list | None = None) -> dict[str, Any]:
    """One test group's tour of B, refinements on A and their scores; with ``examples`` (a list), the busiest
    frame of A and of B with the detections before and after the system's refinement is appended to it."""
    from r1det.bench.detector_eval import above, found_boxes, predict_online
    from r1det.bench.refinement_figures import example
    from r1det.bench.refinement_loop import Wiring, explore, perturbed
    from r1det.bench.shift import proposal_recall
    from r1det.detection.online.dataset import confirmed_self_labels
    from r1det.refinement.exploration import load_trajectory
    from r1det.refinement.selection import SelectorConfig

    names = [i.name for i in sim.catalog.groups[g]]
    threshold = detector.config.score_threshold
    traj = load_trajectory()
    tour = perturbed(traj, np.random.default_rng([seed, g, 31]), cfg.view_jitter_deg)
    snap.restore()
    b = explore(sim, detector, tour, g, "B", record_only=True, score_every=cfg.score_every, desc=f"group {g} tour B")
    before_b, ap_before_b = _voc(b.dets, b.frames, names)
    out: dict[str, Any] = {"objects": names, "frames_B": len(b.frames), "before_B": before_b,
                           "ap_before_B": ap_before_b, "poses_B": _poses(sim, names),
                           "before_B_at_threshold": _map(above(b.dets, threshold), b.frames, names)}
    wirings = {"weak": (Wiring(), None), "paper_thresholds": (Wiring(), SelectorConfig(0.3, 0.4, 0.1)),
               "al_only": (Wiring(self_labels=False, asks="human"), None),
               "ssl_only": (Wiring(self_labels=True, asks="none"), None)}
    frames_a = None
    for variant in cfg.variants:
        snap.restore()
        if variant == "full":
            assert frames_a is not None  # "weak" runs first
            samples = [(f.image, list(zip(f.labels, f.boxes))) for f in frames_a]
            exp = None
        else:
            wiring, thresholds = wirings[variant]
            exp = explore(sim, detector, traj, g, "A", wiring, thresholds, cfg.tracker, score_every=cfg.score_every,
                          desc=f"group {g} explore A ({variant})")
            samples = exp.samples()
            if variant == "weak":
                frames_a, dets_before = exp.frames, exp.dets
                before_a, ap_before = _voc(dets_before, frames_a, names)
                out.update(frames_A=len(frames_a), before_A=before_a, ap_before_A=ap_before,
                           poses_A=_poses(sim, names),
                           before_A_at_threshold=_map(above(dets_before, threshold), frames_a, names),
                           # the boxes a test proposal covers (before the box refiner moves it)
                           proposal_recall_A=proposal_recall(detector.extractor, frames_a))
        # the service extracts an annotated frame's features as it arrives (during the exploration); the
        # update at the end of the round is the retraining alone: the two are timed apart
        extract_s = update_s = 0.0
        retrained: list[str] = []
        left_out: dict[str, int] = {}
        if samples:  # no annotation at all (e.g. nothing sure enough to self-label): the model stays
            t0 = time.perf_counter()
            # as the service does: a self-labelled frame is partial, and is kept for the classes that
            # another annotation of the round names; self-supervision alone has no other annotation
            partial = None if exp is None else [who == "self" for who in exp.annotators()]
            prepared = detector.prepare_refinement(samples, partial)
            t1 = time.perf_counter()
            if detector.config.confirm_self_labels and variant != "ssl_only":  # as refine_prepared would, counted
                prepared, left_out = confirmed_self_labels(prepared)
            retrained = [r.label for r in detector.refine_prepared(prepared, confirm_self_labels=False)] \
                if prepared else []
            extract_s, update_s = t1 - t0, time.perf_counter() - t1
        assert frames_a is not None
        after_a = predict_online(detector, frames_a, f"group {g} {variant}: score A", score_threshold=-math.inf)
        after_b = predict_online(detector, b.frames, f"group {g} {variant}: score B", score_threshold=-math.inf)
        map_a, ap_a = _voc(after_a, frames_a, names)
        map_b, ap_b = _voc(after_b, b.frames, names)
        row: dict[str, Any] = {"after_A": map_a, "ap_after_A": ap_a, "after_B": map_b, "ap_after_B": ap_b,
                               "after_A_at_threshold": _map(above(after_a, threshold), frames_a, names),
                               "after_B_at_threshold": _map(above(after_b, threshold), b.frames, names),
                               "boxes_found_A": found_boxes(after_a, frames_a, names),
                               "boxes_found_A_at_threshold": found_boxes(above(after_a, threshold), frames_a, names),
                               "images": len(samples), "extract_s": extract_s, "update_s": update_s,
                               "retrained": retrained, "self_labels_left_out": left_out}
        if variant == "weak" and examples is not None:
            shown = lambda dets: above(dets, threshold)  # noqa: E731  (what the robot shows)
            examples += [e for e in (example(g, "A", frames_a, shown(dets_before), shown(after_a), names),
                                     example(g, "B", b.frames, shown(b.dets), shown(after_b), names)) if e is not None]
        if exp is not None:
            by_seq = dict(zip(exp.seqs, exp.frames))
            tea, sel, trk = exp.counts["teacher"], exp.counts["selector"], exp.counts["tracker"]
            row.update(
                manual_images=tea["images_annotated"], manual_boxes=tea["boxes_drawn"],
                al_images=sel["asked"]["total"], al_boxes=exp.asked_boxes, ssl_images=sel["self_labelled"],
                by=exp.by_annotator(), tracker_answers=trk["answered_by_tracker"],
                handovers=trk["by_cause"], track_failures=trk["track_failures"],
                tracker_map=_label_map(exp.labelled, by_seq, names, {"tracker"}),
                tracker_errors=_label_errors(exp.labelled, by_seq, names, {"tracker"}),
                pseudo_map=_label_map(exp.labelled, by_seq, names, {"self", "tracker", "teacher"}),
                explore_sim_s=exp.sim_s, explore_wall_s=exp.wall_s, scored=exp.counts["scored"],
                pauses=exp.counts["controls"]["pause"], explorer=exp.counts["explorer"]["state"])
        out[variant] = row
        print(f"  group {g} {variant}: A {out['before_A']:.3f} -> {row['after_A']:.3f}, "
              f"B {out['before_B']:.3f} -> {row['after_B']:.3f}, {row['images']} images"
              + (f" ({row['manual_images']} from the teacher)" if exp is not None else ""), file=sys.stderr)
    snap.restore()
    return out


def _seed(cfg: RefinementBenchConfig, extractor, seed: int, examples: list | None) -> dict[str, Any]:
    """One seed's supervised phase and groups (the JSON's ``seeds[seed]``)."""
    from r1det.detection.online.detector import OnlineDetector
    from r1det.sim import SimConfig, Simulator

    print(f"seed {seed}: supervised phase on the 21 test objects", file=sys.stderr)
    with Simulator(SimConfig(width=320, height=240, seed=seed, catalog_seed=seed)) as sim, \
            tempfile.TemporaryDirectory(prefix="r1det-bench-refinement-") as tmp:
        detector = OnlineDetector(extractor)
        supervised = _supervised(sim, detector, cfg)
        snap = _Snapshot(detector, Path(tmp))
        groups = {str(g): _group(sim, detector, snap, g, cfg, seed, examples) for g in cfg.groups}
    return {"supervised": supervised, "groups": groups}


def _seed_job(cfg: RefinementBenchConfig, weights: Path, seed: int, keep: bool) -> tuple[dict[str, Any], list]:
    """:func:`_seed` in a worker process of ``--jobs`` (its own extractor and torch threads)."""
    import torch

    from r1det.detection.offline.extractor import FeatureExtractor

    torch.set_num_threads(cfg.threads)
    examples: list = []
    return _seed(cfg, FeatureExtractor.from_weights(weights), seed, examples if keep else None), examples


def run(cfg: RefinementBenchConfig, weights: Path, examples: list | None = None, jobs: int = 1) -> dict[str, Any]:
    """Run the protocol; returns the JSON dictionary. With ``examples`` (a list), the first seed's example
    frames (:class:`r1det.bench.refinement_figures.Example`) are appended to it. With ``jobs`` > 1 the seeds
    run in that many worker processes at once (spawned, each with ``cfg.threads`` torch threads): the
    results are the same as one after the other, the seconds are not comparable with a quiet run's."""
    import torch

    t_start = time.perf_counter()
    torch.set_num_threads(cfg.threads)
    load_before = os.getloadavg()
    seeds: dict[str, Any] = {}
    first = cfg.seeds[0]
    if jobs > 1 and len(cfg.seeds) > 1:
        # spawned, not forked: a worker starts clean (MuJoCo's EGL context, torch's thread pool)
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(min(jobs, len(cfg.seeds)), mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = {s: pool.submit(_seed_job, cfg, weights, s, s == first and examples is not None)
                       for s in cfg.seeds}
            for s, fut in futures.items():
                seeds[str(s)], kept = fut.result()
                if examples is not None:
                    examples += kept
    else:
        from r1det.detection.offline.extractor import FeatureExtractor

        extractor = FeatureExtractor.from_weights(weights)
        for seed in cfg.seeds:
            seeds[str(seed)] = _seed(cfg, extractor, seed, examples if seed == first else None)
    return {"benchmark": "refinement", "config": dataclasses.asdict(cfg), "weights": str(weights),
            "machine": {"cpu_count": os.cpu_count(), "torch_threads": torch.get_num_threads(), "jobs": jobs,
                        "load_average_before": list(load_before), "load_average_after": list(os.getloadavg()),
                        "python": platform.python_version(), "torch": torch.__version__},
            "seeds": seeds, "summary": summarise(seeds, cfg), "total_s": time.perf_counter() - t_start}


def _values(seeds: dict[str, Any], key: str, variant: str | None) -> np.ndarray:
    """[seeds, groups] of ``key`` (a group's own field when ``variant`` is None, else the variant's)."""
    return np.array([[(grp if variant is None else grp[variant])[key] for grp in s["groups"].values()]
                     for s in seeds.values()], float)


def summarise(seeds: dict[str, Any], cfg: RefinementBenchConfig) -> dict[str, Any]:
    """Means over groups and seeds (and the spread over seeds of the group means) of every table's columns."""
    def stat(a: np.ndarray) -> dict[str, Any]:
        per_seed = np.nanmean(a, axis=1)
        return {"mean": float(np.nanmean(a)), "seed_std": float(np.std(per_seed)),
                "per_group": [float(v) for v in np.nanmean(a, axis=0)]}

    # a JSON from before the ranking (docs/paper.json) has the mAP at the threshold alone
    ranked = all("before_A_at_threshold" in grp for sd in seeds.values() for grp in sd["groups"].values())
    keys = ["before_A", "before_B"] + (["before_A_at_threshold", "before_B_at_threshold"] if ranked else [])
    out: dict[str, Any] = {k: stat(_values(seeds, k, None)) for k in keys}
    for v in cfg.variants:
        keys = ["after_A", "after_B", "images", "extract_s", "update_s"]
        if ranked:
            keys += ["after_A_at_threshold", "after_B_at_threshold"]
        if v != "full":
            keys += ["manual_images", "manual_boxes", "al_images", "al_boxes", "ssl_images", "tracker_map",
                     "pseudo_map"]
        out[v] = {k: stat(_values(seeds, k, v)) for k in keys}
    return out
