"""The refinement phase in one process and in simulated time, for ``r1det bench refinement``.

The same library objects the modules wire over the bus (``ports/demo.toml``), called in the order their
messages travel in the demo, one simulated frame at a time (30 frames/s, the simulator's rate):

1. the :class:`~r1det.refinement.exploration.Explorer` reads the joints and commands the next pose;
2. every ``score_every``-th frame (6 a second by default: what the detector scores in the demo on 2 idle
   cores) is rendered and scored by the :class:`~r1det.detection.online.detector.OnlineDetector` (the
   model before refinement: the detector's refine state scores with the model it has), counted by the
   explorer (``on_scored``), tracked by the :class:`~r1det.refinement.tracking.AnnotationTracker` and
   decided by the :class:`~r1det.refinement.selection.Selector`;
3. a self-label is kept for the update; an ask goes to the tracker, which answers it from its tracks or
   forwards it to the :class:`~r1det.refinement.teacher.Teacher` (the simulated human, drawing the
   simulator's ground truth of that frame) and pauses the exploration until the answer comes.

Without processes, a busy machine changes nothing: the same seed gives the same frames, the same asks and
the same update. Baselines rewire the loop (:class:`Wiring`): active learning alone sends every ask to
the human and keeps no self-label; self-supervision alone keeps the self-labels and drops the asks.

Every scored frame is kept with its ground truth (the group's objects: distractors have none), so the
frames of an exploration are the test set of the paper's Table I.
"""
from __future__ import annotations

import dataclasses
import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm import tqdm

from r1det.bench.detector_eval import Dets, above, as_dets
from r1det.bus.messages import Annotation, Detections, GroundTruth, Image
from r1det.detection.pretrain.data import LabelledFrame
from r1det.refinement.exploration import Explorer, Step, Trajectory
from r1det.refinement.selection import Selector, SelectorConfig
from r1det.refinement.teacher import Teacher, TeacherConfig
from r1det.refinement.tracking import Actions, AnnotationTracker, TrackerConfig
from r1det.robot import JOINT

#: How asks are answered.
ASK_ROUTES = ("tracker", "human", "none")


@dataclass(frozen=True)
class Wiring:
    """Which parts of the weak supervision run.

    Attributes:
        self_labels: the selector's sure frames become self-labels.
        asks: "tracker" (the paper's system: the tracker answers what it can and forwards the rest to the
            human), "human" (every ask to the human: active learning alone, the paper's prior work) or
            "none" (asks dropped: self-supervision alone).
    """

    self_labels: bool = True
    asks: str = "tracker"

    def __post_init__(self) -> None:
        if self.asks not in ASK_ROUTES:
            raise ValueError(f"asks must be one of {ASK_ROUTES}, got {self.asks!r}")


@dataclass
class Labelled:
    """An annotated frame kept for the update: its image uint8 [H, W, 3], boxes float32 [K, 4] (xyxy pixels),
    K labels, who gave them ("self", "tracker", "teacher") and the frame's seq."""

    seq: int
    image: np.ndarray
    boxes: np.ndarray
    labels: list[str]
    annotator: str


@dataclass
class Exploration:
    """What one exploration gave.

    Attributes:
        frames: every scored frame with the ground truth of the scene's objects (``source`` = arrangement,
            ``scene`` = group), in order; seqs: their simulator seqs.
        dets: the model's detections on each frame, every one ranked (no score cut: the selector saw those above
            the detector's threshold, ``detector_eval.above``).
        labelled: annotated frames by seq (the last annotation of a frame wins: a human's answer after a
            tracker's is the one kept).
        asked_boxes: ground-truth boxes in the frames the selector asked about (the boxes a human would have
            drawn had every ask reached one).
        counts: the selector's, tracker's, teacher's and explorer's numbers.
        sim_s: simulated seconds; wall_s: seconds it took here.
    """

    frames: list[LabelledFrame] = field(default_factory=list)
    seqs: list[int] = field(default_factory=list)
    dets: list[Dets] = field(default_factory=list)
    labelled: dict[int, Labelled] = field(default_factory=dict)
    asked_boxes: int = 0
    counts: dict[str, Any] = field(default_factory=dict)
    sim_s: float = 0.0
    wall_s: float = 0.0

    def samples(self) -> list[tuple[np.ndarray, list[tuple[str, np.ndarray]]]]:
        """The annotated frames as ``OnlineDetector.refine`` takes them."""
        return [(lab.image, list(zip(lab.labels, lab.boxes))) for lab in self.labelled.values()]

    def annotators(self) -> list[str]:
        """Who annotated each of :meth:`samples`, in the same order ("self", "tracker", "teacher")."""
        return [lab.annotator for lab in self.labelled.values()]

    def by_annotator(self) -> dict[str, int]:
        """Annotated frames per annotator, in order of first annotation."""
        return dict(Counter(self.annotators()))


def perturbed(trajectory: Trajectory, rng: np.random.Generator, degrees: float = 6.0,
              heave_m: float = 0.04) -> Trajectory:
    """The trajectory with every step's joints moved by up to ``degrees`` (revolute) or ``heave_m`` metres
    (torso heave), within the joint limits: "other view poses" of the same tour (the paper's Table III)."""
    steps = []
    for step in trajectory.steps:
        joints = {}
        for j, v in step.joints.items():
            span = heave_m if j == "torso_heave" else np.radians(degrees)
            lo, hi = JOINT[j].limits
            joints[j] = float(np.clip(v + rng.uniform(-span, span), lo, hi))
        steps.append(Step(step.name, joints, step.dwell))
    return dataclasses.replace(trajectory, steps=tuple(steps), source=f"{trajectory.source} (perturbed)")


def _detections(dets: Dets, seq: int, stamp: float, classes: list[str], width: int, height: int) -> Detections:
    boxes, scores, labels = dets
    return Detections(seq=seq, stamp=stamp, image_seq=seq, boxes=boxes.astype(np.float32),
                      scores=scores.astype(np.float32), labels=list(labels), classes=list(classes), width=width,
                      height=height)


def explore(sim, detector, trajectory: Trajectory, group: int, arrangement: str, wiring: Wiring | None = None,
            selector: SelectorConfig | None = None, tracker: TrackerConfig | None = None,
            teacher: TeacherConfig | None = None, score_every: int = 5, max_s: float = 600.0,
            record_only: bool = False, desc: str = "explore",
            track_factory: Callable[[str], Any] | None = None) -> Exploration:
    """Explore test group ``group``'s table in ``arrangement`` with the weak supervision of ``wiring``.

    Args:
        sim: an ``r1det.sim.Simulator`` (its default table shift). detector: the model that scores.
        trajectory: the explorer's poses. score_every: the detector scores one frame in this many.
        record_only: only walk and score (no selector, tracker or teacher): an evaluation tour.
        max_s: simulated seconds after which the tour is cut (counted in ``counts["cut"]``).
    Returns:
        the :class:`Exploration`.
    """
    wiring = wiring or Wiring()
    t_wall = time.perf_counter()
    info = sim.scene_table(group, arrangement)
    objects = set(info.objects)
    now = [0.0]
    clock = lambda: now[0]  # noqa: E731  (the tracker's and teacher's clock: simulated seconds)
    explorer = Explorer(trajectory)
    sel = Selector(selector)
    trk = AnnotationTracker(tracker, clock=clock, **({"track_factory": track_factory} if track_factory else {}))
    tea = Teacher(teacher, clock=clock)
    sel.start()
    trk.propagate()
    out = Exploration()
    images: dict[int, np.ndarray] = {}
    controls: list[str] = []
    t0 = float(sim.data.time)
    explorer.start(0.0)
    frame_no = 0
    bar = tqdm(desc=desc, unit="frame", mininterval=2, leave=False)

    def handle(actions: Actions) -> None:
        for ann in actions.annotations:
            image = ann.image.data if ann.image is not None else images.get(ann.image_seq)
            if image is not None:
                out.labelled[ann.image_seq] = Labelled(ann.image_seq, image, np.asarray(ann.boxes, np.float32),
                                                       list(ann.labels), ann.annotator)
        for ask in actions.asks:
            tea.ask(ask)
        for ctl in actions.exploration:
            controls.append(str(ctl[0]))
            if ctl[0] == "pause" and explorer.running:
                explorer.pause(now[0], str(ctl[1]) if len(ctl) > 1 else "")
            elif ctl[0] == "resume" and explorer.state == "paused":
                explorer.resume(now[0])

    while explorer.state not in ("finished", "failed") and now[0] < max_s:
        now[0] = float(sim.data.time) - t0
        cmd = explorer.on_joints(sim.joints(), now[0])
        if cmd.head or cmd.torso:
            sim.set_joint_targets({**cmd.head, **cmd.torso})
        sim.step()
        frame_no += 1
        if frame_no % score_every:
            continue
        frame = sim.render(("head",))
        cam = frame.cameras["head"]
        h, w = cam.rgb.shape[:2]
        gt = [g for g in cam.gt if g.label in objects]
        boxes = np.array([g.box for g in gt], np.float32).reshape(-1, 4)
        labels = [g.label for g in gt]
        # every detection is kept for the mAP (VOC ranks them all); the selector sees the operating threshold's
        ranked = as_dets(detector.predict(cam.rgb, score_threshold=-math.inf))
        result = above([ranked], detector.config.score_threshold)[0]
        explorer.on_scored()
        out.frames.append(LabelledFrame(cam.rgb, boxes, labels, arrangement, group))
        out.seqs.append(frame.seq)
        out.dets.append(ranked)
        bar.update(1)
        if record_only:
            continue
        seq = frame.seq
        images[seq] = cam.rgb
        tea.add_truth(GroundTruth(seq=seq, stamp=now[0], image_seq=seq, camera="head", boxes=boxes, labels=labels,
                                  visible_px=np.array([g.visible_px for g in gt], np.int32)))
        image = Image(seq=seq, stamp=now[0], width=w, height=h, encoding="rgb8", data=cam.rgb)
        handle(trk.on_frame(seq, cam.rgb))
        decided = sel.select(seq, image, _detections(result, seq, now[0], detector.classes, w, h))
        if decided is not None and decided.annotation is not None and wiring.self_labels:
            handle(Actions(annotations=[decided.annotation]))
        if decided is not None and decided.request is not None:
            out.asked_boxes += len(labels)
            if wiring.asks == "tracker":
                handle(trk.on_ask(decided.request))
            elif wiring.asks == "human":
                tea.ask(decided.request)
        for reply in tea.poll():
            if wiring.asks == "tracker":
                handle(trk.on_reply(reply))
            else:
                handle(Actions(annotations=[_with_image(reply, images)]))
        handle(trk.tick())
    bar.close()
    out.sim_s = now[0]
    out.wall_s = time.perf_counter() - t_wall
    out.counts = {"selector": sel.stats(), "tracker": trk.stats(), "teacher": tea.stats(),
                  "explorer": {"state": explorer.state, "reason": explorer.reason, "scored": list(explorer.scored),
                               "short": explorer.short, "duration_s": explorer.duration_s},
                  "controls": {"pause": controls.count("pause"), "resume": controls.count("resume")},
                  "cut": int(explorer.state not in ("finished", "failed")), "scored": len(out.frames)}
    return out


def _with_image(reply: Annotation, images: dict[int, np.ndarray]) -> Annotation:
    """A human's reply routed straight to the detector (no tracker): it carries its frame, as the tracker's do."""
    data = images.get(reply.image_seq)
    if data is None:
        return reply
    h, w = data.shape[:2]
    return dataclasses.replace(reply, image=Image(seq=reply.image_seq, width=w, height=h, encoding="rgb8", data=data))
