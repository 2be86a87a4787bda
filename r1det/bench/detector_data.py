"""Frames of the detector benchmark: hand-held sequences of the test objects and table-top views.

Hand-held frames follow the supervised phase of the paper: the teacher shows one object and moves it
through the iCubWorld-Transformations motions; the simulator is stepped between two renders so that
consecutive frames differ. Table-top frames are head-camera views of a test group on the table in
arrangement A or B (the scene's own seed 0, the arrangement every other benchmark uses), seen from
random head poses near the table's home pose, like the exploration of the refinement phase.

Ground-truth boxes come from the simulator's segmentation render (``Frame.cameras[cam].gt``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from r1det.detection.pretrain.data import LabelledFrame, keep_valid_boxes

__all__ = ["HandheldSpec", "TableSpec", "handheld_frames", "table_frames", "frames_per_motion"]

#: Head pose range of the table-top views (radians): around the table's home pitch, ±0.35 of yaw.
TABLE_PITCH = (0.36, 0.62)
TABLE_YAW = (-0.35, 0.35)
#: Simulator steps (1/30 s each) after a new head target, so the head has (nearly) arrived.
TABLE_SETTLE_STEPS = 12


@dataclass(frozen=True)
class HandheldSpec:
    """Which hand-held frames to render.

    Attributes:
        frames_per_object: frames kept per object, spread evenly over ``motions``.
        motions: motion names (``r1det.sim.MOTIONS``).
        scene_seed: seed of every ``scene_handheld`` call (teacher look, motion phases and speeds).
        steps_between: simulator steps between two renders (1/30 s each at the default rate).
    """

    frames_per_object: int
    motions: tuple[str, ...]
    scene_seed: int
    steps_between: int = 4

    def __post_init__(self) -> None:
        if self.frames_per_object < 1 or self.steps_between < 1:
            raise ValueError(f"frames_per_object and steps_between must be >= 1, got {self.frames_per_object}, "
                             f"{self.steps_between}")
        if not self.motions:
            raise ValueError("motions must name at least one hand-held motion")
        if self.scene_seed < 0:
            raise ValueError(f"scene_seed must be >= 0, got {self.scene_seed}")


@dataclass(frozen=True)
class TableSpec:
    """Which table-top frames to render.

    Attributes:
        groups: test group indices. arrangements: "A" and/or "B".
        frames_per_scene: views kept per (group, arrangement).
        pose_seed: seed of the random head poses.
        shift: the table shift's factors (:mod:`r1det.sim.shift`); None: the simulator's default (all on).
    """

    groups: tuple[int, ...]
    arrangements: tuple[str, ...] = ("A", "B")
    frames_per_scene: int = 10
    pose_seed: int = 0
    shift: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        if self.frames_per_scene < 1:
            raise ValueError(f"frames_per_scene must be >= 1, got {self.frames_per_scene}")
        if any(a not in ("A", "B") for a in self.arrangements) or not self.arrangements:
            raise ValueError(f"arrangements must be a non-empty subset of ('A', 'B'), got {self.arrangements}")


def frames_per_motion(total: int, n_motions: int) -> list[int]:
    """Split ``total`` frames over ``n_motions`` motions as evenly as possible (first ones get the rest)."""
    if n_motions < 1 or total < 0:
        raise ValueError(f"expected n_motions >= 1 and total >= 0, got {n_motions}, {total}")
    base, extra = divmod(total, n_motions)
    return [base + (1 if i < extra else 0) for i in range(n_motions)]


def _head_frame(sim, source: str, scene: int, only: str | None = None) -> LabelledFrame | None:
    """The head camera's render with its valid ground-truth boxes (those of ``only``, or of every visible
    object); None when no box is left."""
    cam = sim.render(("head",)).cameras["head"]
    h, w = cam.rgb.shape[:2]
    gt = [g for g in cam.gt if only is None or g.label == only]
    boxes, labels = keep_valid_boxes(np.array([g.box for g in gt], np.float32), [g.label for g in gt], h, w)
    if len(boxes) == 0:
        return None
    return LabelledFrame(np.ascontiguousarray(cam.rgb), boxes, labels, source, scene)


def handheld_frames(sim, objects: Sequence[str], spec: HandheldSpec,
                    desc: str = "render hand-held") -> list[LabelledFrame]:
    """Hand-held frames of each object, its GT box only.

    Args:
        sim: an ``r1det.sim.Simulator`` (head camera). objects: catalog instance names.
    Returns:
        ``len(objects) * spec.frames_per_object`` LabelledFrames (image uint8 [H, W, 3], boxes float32 [1, 4]
        xyxy pixels, labels [name]); ``source`` is the motion, ``scene`` the object's index in ``objects``.
        A render where the object is hidden is skipped (the sequence goes on).
    Raises:
        RuntimeError: if an object stays invisible for 4x the frames asked of a motion (+10).
    """
    out: list[LabelledFrame] = []
    counts = frames_per_motion(spec.frames_per_object, len(spec.motions))
    bar = tqdm(total=len(objects) * spec.frames_per_object, desc=desc, unit="frame", mininterval=2)
    for k, name in enumerate(objects):
        for motion, n in zip(spec.motions, counts):
            if n == 0:
                continue
            sim.scene_handheld(name, motion, seed=spec.scene_seed)
            kept = tries = 0
            while kept < n:
                if tries >= 4 * n + 10:
                    raise RuntimeError(f"{name} ({motion}) was visible in only {kept} of {tries} renders")
                tries += 1
                for _ in range(spec.steps_between):
                    sim.step()
                frame = _head_frame(sim, motion, k, only=name)
                if frame is None:
                    continue
                out.append(frame)
                kept += 1
                bar.update(1)
    bar.close()
    return out


def table_frames(sim, spec: TableSpec, desc: str = "render table-top") -> list[LabelledFrame]:
    """Head-camera views of each (group, arrangement), every visible object's GT box.

    Returns:
        LabelledFrames (``source`` = arrangement, ``scene`` = group); views with no visible object are
        skipped, so a scene gives ``spec.frames_per_scene`` frames unless the head keeps missing the table
        (at most 3x as many views are tried).
    """
    rng = np.random.default_rng([spec.pose_seed, 17])
    out: list[LabelledFrame] = []
    scenes = [(g, a) for g in spec.groups for a in spec.arrangements]
    bar = tqdm(total=len(scenes) * spec.frames_per_scene, desc=desc, unit="frame", mininterval=2)
    for group, arrangement in scenes:
        sim.scene_table(group, arrangement, shift=spec.shift)
        kept = 0
        for _ in range(3 * spec.frames_per_scene):
            if kept == spec.frames_per_scene:
                break
            sim.set_joint_targets({"neck_pitch": float(rng.uniform(*TABLE_PITCH)),
                                   "neck_yaw": float(rng.uniform(*TABLE_YAW))})
            for _ in range(TABLE_SETTLE_STEPS):
                sim.step()
            frame = _head_frame(sim, arrangement, group)
            if frame is None:
                continue
            out.append(frame)
            kept += 1
            bar.update(1)
    bar.close()
    return out
