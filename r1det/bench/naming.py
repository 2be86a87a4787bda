"""``r1det bench naming``: "what is this" on the 21 test objects, each taught from the blobber's boxes.

What the demo and ``tests/e2e/test_supervised_phase.py`` do, without processes or Zenoh, with the same
library objects on the simulator's frames (one process, deterministic: every frame is used, none is
dropped by a busy machine):

1. Teaching, for each test object ``k`` in catalogue order: the teacher shows it in the ``mixed`` motion
   (scene seed ``teach_seed + k``); for ``preroll`` frames the head is driven to the gaze's home (as the
   gaze module does between two objects; the first object starts with the gaze stopped), then the gaze
   tracks the closest blob (``servo_target`` with the pose of the blob's frame) while each RGB frame and
   the box that ``closest_blob`` found on its depth go through the detector's teaching
   ``Collector`` (with the ``DetectorServiceConfig`` settings, ``--set``) until ``train_frames``
   samples; then ``OnlineDetector.train``. With ``--boxes gt`` the simulator's true boxes replace the
   blob's (the control that isolates the blob boxes' share of the errors).
2. Naming: each object again in another motion and seed (``rotation2d``, ``test_seed + k``), the head
   at the gaze's home as in the application after teaching (``--head object``: looking at the object).
   Every ``score_every``-th frame is scored by the detector, as the module's rate limit does; from
   ``settle`` seconds on, "what is this" is answered at each scored frame by the manager's rule
   (:func:`r1det.manager.scene.name_shown` over the scored frames of the last ``window`` seconds: per frame
   the most confident detection on the closest blob of that frame's depth, the blobber's box; a frame with
   no blob is answered at the image centre). ``--rule centre`` answers at the image centre alone (the
   manager's rule before issue 11: :func:`r1det.manager.scene.name_at_centre`).

Reports per object and overall: naming accuracy (answers right), the answers of the e2e test's protocol
(five questions 1 s apart from ``settle``, right if the object is named more often than any other), and
the blob boxes' quality during teaching (fraction of collected samples with IoU >= 0.7 with the true box,
mean IoU). Prints a table and writes JSON.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from r1det.boxes import pair_iou
from r1det.detection.service.config import DetectorServiceConfig

IOU_GOOD = 0.7
TEACHING_KEYS = ("min_box_px", "train_stride", "frame_buffer")  # the DetectorServiceConfig fields the bench uses


@dataclass(frozen=True)
class NamingBenchConfig:
    """Benchmark settings (defaults: the full run; ``--quick``: 3 objects, 40 frames each).

    Attributes:
        n_objects: the first n test objects (``Catalog.test``, ordered by group; 3 = the e2e test's).
        train_frames: samples collected per object (150 in the paper, the demo and the e2e test).
        teach_motion / test_motion: hand-held motions for teaching and naming.
        teach_seed / test_seed: object ``k`` is taught with scene seed ``teach_seed + k``, named with ``test_seed + k``.
        preroll: frames between the scene change and "have a look" (0.5 s at 30 frames/s in the demo).
        max_teach_frames: frames rendered at most while teaching one object (then it is not learned).
        settle: seconds of the naming scene before the first question (2 s in the demo and the e2e test).
        test_seconds: seconds of questions after ``settle``.
        score_every: the detector scores one frame in this many (4: 7.5 of 30 frames/s).
        window: seconds of scored frames the answer is drawn from (0: the latest frame only).
        boxes: "blob" (the blobber's) or "gt" (the simulator's true boxes) for teaching.
        head: "home" (the gaze's home, as after teaching in the application) or "object" while naming.
        rule: "blob" (the manager's: the detection on the blob, else at the centre) or "centre".
        width, height: image size. threads: torch CPU threads.
    """

    n_objects: int = 21
    train_frames: int = 150
    teach_motion: str = "mixed"
    test_motion: str = "rotation2d"
    teach_seed: int = 0
    test_seed: int = 100
    preroll: int = 15
    max_teach_frames: int = 1800
    settle: float = 2.0
    test_seconds: float = 5.0
    score_every: int = 4
    window: float = 1.0
    boxes: str = "blob"
    head: str = "home"
    rule: str = "blob"
    width: int = 320
    height: int = 240
    threads: int = 2

    def __post_init__(self) -> None:
        if not 1 <= self.n_objects <= 21:
            raise ValueError(f"n_objects must be 1..21, got {self.n_objects}")
        if min(self.train_frames, self.score_every, self.threads, self.max_teach_frames) < 1 or self.preroll < 0:
            raise ValueError("train_frames, score_every, threads and max_teach_frames must be >= 1, preroll >= 0")
        if self.settle < 0 or self.test_seconds <= 0 or self.window < 0:
            raise ValueError("settle and window must be >= 0 seconds, test_seconds > 0")
        if (self.boxes, self.head, self.rule) not in {(b, h, r) for b in ("blob", "gt") for h in ("home", "object")
                                                      for r in ("blob", "centre")}:
            raise ValueError(f"boxes must be blob|gt, head home|object and rule blob|centre, got {self.boxes!r}, "
                             f"{self.head!r}, {self.rule!r}")

    @classmethod
    def quick(cls, **overrides: Any) -> NamingBenchConfig:
        """The ``--quick`` preset: the e2e test's three objects, 40 teaching frames, 3 s of questions."""
        return cls(**{"n_objects": 3, "train_frames": 40, "test_seconds": 3.0, **overrides})


def _pose(joints: dict[str, float]):
    from r1det.perception.gaze import HeadPose

    return HeadPose(joints["neck_pitch"], joints["neck_yaw"])


def teach(sim, detector, name: str, seed: int, home, cfg: NamingBenchConfig, scfg: DetectorServiceConfig,
          gaze_cfg) -> dict[str, Any]:
    """Teach ``name`` from blob (or true) boxes; returns the teaching record (IoUs of the samples, timings)."""
    from r1det.boxes import centre
    from r1det.detection.service.box_gate import BoxGate
    from r1det.detection.service.teaching import Collector, FrameBuffer
    from r1det.perception.blob import closest_blob
    from r1det.perception.gaze import servo_target

    sim.scene_handheld(name, cfg.teach_motion, seed)
    t0 = time.perf_counter()
    for _ in range(cfg.preroll):
        if home is not None:
            sim.set_joint_targets(home.as_joints())
        sim.step()
        sim.render(("head",))
    buffer = FrameBuffer(scfg.frame_buffer)
    collector = Collector(name, cfg.train_frames, buffer, scfg.min_box_px, gate=BoxGate(scfg.train_stride))
    ious: list[float] = []
    frames = 0
    while not collector.done and frames < cfg.max_teach_frames:
        sim.step()
        frame = sim.render(("head",))
        frames += 1
        cam = frame.cameras["head"]
        gt = next((g.box for g in cam.gt if g.label == name), None)
        blob = closest_blob(cam.depth)
        box = blob.box if cfg.boxes == "blob" and blob is not None else gt if cfg.boxes == "gt" else None
        if blob is not None:  # the gaze follows the blob, as in the application (also with --boxes gt)
            target = servo_target(*centre(blob.box), _pose(frame.joints), gaze_cfg)
            if target is not None:
                sim.set_joint_targets(target.as_joints())
        buffer.put(frame.seq, cam.rgb)
        if box is None:
            continue
        before = collector.count
        collector.add_box(frame.seq, np.asarray(box, np.float32))
        if collector.count > before:
            ious.append(pair_iou(collector.samples[-1][1], gt))
    collect_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    learned = collector.done
    fit_s = 0.0
    if learned:  # train() split in its two halves: the service extracts while collecting, then fits
        prepared = detector.prepare(name, collector.samples)
        t2 = time.perf_counter()
        detector.train_prepared(name, prepared)
        fit_s = time.perf_counter() - t2
    return {"learned": learned, "frames_rendered": frames, "samples": collector.count, "refused": collector.refused,
            "ious": [round(v, 4) for v in ious], "collect_s": round(collect_s, 2),
            "train_s": round(time.perf_counter() - t1, 2), "fit_s": round(fit_s, 3)}


def name_it(sim, detector, name: str, seed: int, home, cfg: NamingBenchConfig) -> dict[str, Any]:
    """Show ``name`` in the test motion and answer "what is this" at every scored frame after ``settle``."""
    from r1det.manager.scene import name_shown
    from r1det.perception.blob import closest_blob

    info = sim.scene_handheld(name, cfg.test_motion, seed)
    rate = sim.config.rate_hz
    n = round((cfg.settle + cfg.test_seconds) * rate)
    scored: list[tuple[float, np.ndarray, np.ndarray, list[str]]] = []
    blobs: list[np.ndarray | None] = []  # the blob box of each scored frame (None: none, or --rule centre)
    answers: list[tuple[float, str | None]] = []
    centre: list[str] = []  # the label the rule gives each scored frame alone ("-": none)
    predict_s = 0.0
    for k in range(1, n + 1):
        if cfg.head == "home" and home is not None:
            sim.set_joint_targets(home.as_joints())
        sim.step()
        frame = sim.render(("head",))
        if k % cfg.score_every:
            continue
        t = k / rate
        t0 = time.perf_counter()
        dets = detector.predict(frame.cameras["head"].rgb)
        predict_s += time.perf_counter() - t0
        scored.append((t, dets.boxes.numpy(), dets.scores.numpy(), list(dets.labels)))
        blob = closest_blob(frame.cameras["head"].depth) if cfg.rule == "blob" else None
        blobs.append(None if blob is None else np.asarray(blob.box, np.float32))
        centre.append(name_shown([scored[-1][1:]], blobs[-1:], cfg.width, cfg.height) or "-")
        if t >= cfg.settle:
            first = next(i for i, s in enumerate(scored) if s[0] > t - cfg.window - 1e-9) if cfg.window > 0 \
                else len(scored) - 1
            recent = [s[1:] for s in scored[first:]]
            answers.append((t, name_shown(recent, blobs[first:], cfg.width, cfg.height)))
    right = [a == name for _, a in answers]
    asked = [next(a for t, a in answers if t >= cfg.settle + q - 1e-9) for q in range(5)
             if any(t >= cfg.settle + q - 1e-9 for t, _ in answers)]
    counts = {a: asked.count(a) for a in set(asked) if a is not None}
    e2e = counts.get(name, 0) >= 1 and all(counts[name] > c for a, c in counts.items() if a != name)
    return {"accuracy": float(np.mean(right)) if right else 0.0, "answers": [a or "-" for _, a in answers],
            "e2e_answers": [a or "-" for a in asked], "e2e_named": bool(e2e), "frame_labels": centre,
            "scene_home": info.home,
            "predict_ms": round(1000 * predict_s / max(1, len(scored)), 1)}


def run(cfg: NamingBenchConfig, scfg: DetectorServiceConfig | None = None, weights: str | None = None,
        progress: bool = True) -> dict[str, Any]:
    """Teach every object, then name each; returns the results dict (see :func:`format_table`)."""
    scfg = scfg or DetectorServiceConfig()
    import torch
    from tqdm import tqdm

    from r1det.detection.offline.extractor import FeatureExtractor
    from r1det.detection.online.detector import OnlineDetector
    from r1det.perception.gaze import GazeConfig
    from r1det.sim import SimConfig, Simulator

    torch.set_num_threads(cfg.threads)
    detector = OnlineDetector(FeatureExtractor.from_weights(Path(weights) if weights else None))
    gaze_cfg = GazeConfig(width=cfg.width, height=cfg.height)
    per: dict[str, dict[str, Any]] = {}
    with Simulator(SimConfig(width=cfg.width, height=cfg.height)) as sim:
        names = [o.name for o in sim.catalog.test[: cfg.n_objects]]
        home = None  # the gaze's home: the head pose when it started (the first scene's)
        bar = tqdm(total=2 * len(names), desc="bench naming", unit="step", disable=not progress, file=sys.stderr)
        for k, name in enumerate(names):
            bar.set_postfix_str(f"teach {name}", refresh=False)
            per[name] = {"teach": teach(sim, detector, name, cfg.teach_seed + k, home, cfg, scfg, gaze_cfg)}
            if home is None:
                home = _pose(sim.scene.home)
            bar.update()
        for k, name in enumerate(names):
            bar.set_postfix_str(f"name {name}", refresh=False)
            per[name]["name"] = name_it(sim, detector, name, cfg.test_seed + k, home, cfg)
            bar.update()
        bar.close()
    ious = [v for r in per.values() for v in r["teach"]["ious"]]
    for r in per.values():
        t = r["teach"]
        t["iou0.7_frac"] = float(np.mean(np.asarray(t["ious"]) >= IOU_GOOD)) if t["ious"] else float("nan")
        t["mean_iou"] = float(np.mean(t["ious"])) if t["ious"] else float("nan")
    return {
        "benchmark": "naming", "config": dataclasses.asdict(cfg), "service_config": dataclasses.asdict(scfg),
        "objects": names, "per_object": per,
        "total": {"accuracy": float(np.mean([r["name"]["accuracy"] for r in per.values()])),
                  "e2e_named": int(sum(r["name"]["e2e_named"] for r in per.values())),
                  "learned": int(sum(r["teach"]["learned"] for r in per.values())),
                  "iou0.7_frac": float(np.mean(np.asarray(ious) >= IOU_GOOD)) if ious else float("nan"),
                  "mean_iou": float(np.mean(ious)) if ious else float("nan")},
    }


def format_table(res: dict[str, Any]) -> str:
    head = f"{'object':<11}{'named':>7}{'e2e':>5}{'iou>=0.7':>10}{'mIoU':>6}{'frames':>8}  e2e answers"
    lines = [head, "-" * (len(head) + 30)]
    for name in res["objects"]:
        r = res["per_object"][name]
        t, n = r["teach"], r["name"]
        lines.append(f"{name:<11}{n['accuracy']:>7.2f}{'yes' if n['e2e_named'] else 'NO':>5}{t['iou0.7_frac']:>10.2f}"
                     f"{t['mean_iou']:>6.2f}{t['frames_rendered']:>8}  {' '.join(n['e2e_answers'])}")
    tot = res["total"]
    lines.append("-" * (len(head) + 30))
    lines.append(f"{'all':<11}{tot['accuracy']:>7.3f}{tot['e2e_named']:>5}{tot['iou0.7_frac']:>10.3f}"
                 f"{tot['mean_iou']:>6.2f}")
    lines.append(f"naming accuracy {tot['accuracy']:.3f} over {len(res['objects'])} objects; named by the e2e "
                 f"test's rule: {tot['e2e_named']}/{len(res['objects'])}; learned {tot['learned']}; teaching boxes "
                 f"with IoU >= {IOU_GOOD}: {tot['iou0.7_frac']:.3f} (mean IoU {tot['mean_iou']:.3f})")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="r1det bench naming", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true",
                   help="3 objects (the e2e test's), 40 teaching frames, 3 s of questions")
    p.add_argument("--objects", type=int, help="the first N test objects (default 21)")
    p.add_argument("--train-frames", type=int, help="samples per object (default 150)")
    p.add_argument("--teach-seed", type=int, help="object k is taught with scene seed S+k (default 0)")
    p.add_argument("--test-seed", type=int, help="object k is named with scene seed S+k (default 100)")
    p.add_argument("--window", type=float,
                   help="seconds of detections an answer is drawn from (default 1; 0: one frame)")
    p.add_argument("--boxes", choices=["blob", "gt"], help="teach from the blobber's boxes (default) or the true ones")
    p.add_argument("--head", choices=["home", "object"],
                   help="head while naming: the gaze's home (default) or on the object")
    p.add_argument("--rule", choices=["blob", "centre"],
                   help="the answering rule: the detection on the blob (default, the manager's) or at the centre")
    p.add_argument("--threads", type=int, help="torch CPU threads (default 2)")
    p.add_argument("--weights", help="off-line stage weights (default: the shipped ones)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a DetectorServiceConfig setting of the teaching (repeatable), e.g. --set min_box_px=8")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON")
    a = p.parse_args(argv)
    from r1det.config import build_config, config_to_dict, parse_overrides

    given = {k: v for k, v in {"n_objects": a.objects, "train_frames": a.train_frames, "teach_seed": a.teach_seed,
                               "test_seed": a.test_seed, "window": a.window, "boxes": a.boxes, "head": a.head,
                               "rule": a.rule, "threads": a.threads}.items() if v is not None}
    try:
        cfg = NamingBenchConfig.quick(**given) if a.quick else NamingBenchConfig(**given)
        defaults = config_to_dict(DetectorServiceConfig())
        scfg = build_config(DetectorServiceConfig, {**defaults, **parse_overrides(a.set)})
    except (ValueError, TypeError, KeyError) as e:
        p.error(str(e))
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    res = run(cfg, scfg, a.weights)
    res["wall_s"] = round(time.perf_counter() - t0, 1)
    res["loadavg_before"], res["loadavg_after"] = load_before, os.getloadavg()
    res["machine"] = f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs"
    print(f"r1det naming benchmark: teach {cfg.n_objects} objects from {cfg.boxes} boxes ({cfg.teach_motion}, "
          f"{cfg.train_frames} frames), name them in {cfg.test_motion} (answers over {cfg.window:g} s by the "
          f"{cfg.rule} rule, head at {cfg.head}); teaching settings: "
          + ", ".join(f"{k}={res['service_config'][k]}" for k in TEACHING_KEYS))
    print(f"machine: {res['machine']}; load average {load_before[0]:.2f} -> {res['loadavg_after'][0]:.2f}; "
          f"wall {res['wall_s']:.0f} s")
    print(format_table(res))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=1)
        print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
