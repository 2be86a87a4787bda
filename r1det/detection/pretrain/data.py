"""Data of the off-line pre-training: labelled frames and the cache of frozen-trunk features.

Frames come from the simulator (hand-held and table-top scenes of the PRE-TRAINING instances; test
instances only for measuring proposal recall) or, for tests and when no simulator is available, from
:func:`synthetic_frames` (coloured shapes on noise). Every frame goes through the frozen backbone once;
the resulting :class:`TrunkCache` is what the RPN and RoI head train on.
"""

from __future__ import annotations

import io
from collections import OrderedDict
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor
from tqdm import tqdm

from r1det.detection.offline.backbone import EfficientNetLite0Backbone, images_to_tensor
from r1det.detection.offline.stage import padded_size
from r1det.detection.serialization import atomic_write_bytes

#: Default table shift of the shifted share of the pre-training table scenes (``SimSceneConfig``): the geometric
#: factors of :mod:`r1det.sim.shift`, viewpoint and poses. Measured (docs/sim.md, "The table's domain shift"):
#: adding room and camera lifted the shifted table a little more but cost 0.15 hand-held mAP, most likely as instances
#: of a category differ mostly in colour and texture, which changing light and noise teach the RoI features to
#: ignore; clutter's distractors carry no box and would be learned as background. Rooms, when on, are drawn
#: per scene (keyed by the objects on the table), never a test table's.
PRETRAIN_TABLE_SHIFT: tuple[str, ...] = ("viewpoint", "poses")
MIN_BOX_SIDE = 2.0  # pixels; thinner ground-truth boxes are dropped (the RPN cannot regress to them)


@dataclass
class LabelledFrame:
    """image: uint8 [H, W, 3] RGB; boxes: float32 [G, 4] xyxy pixels; labels: G instance names;
    source: scene kind; scene: index of the scene the frame comes from (within its source)."""

    image: np.ndarray
    boxes: np.ndarray
    labels: list[str]
    source: str
    scene: int = 0

    def __post_init__(self) -> None:
        if self.image.dtype != np.uint8 or self.image.ndim != 3 or self.image.shape[2] != 3:
            raise ValueError(f"image must be uint8 [H, W, 3], got {self.image.dtype} {self.image.shape}")
        self.boxes = np.asarray(self.boxes, dtype=np.float32).reshape(-1, 4)
        if len(self.boxes) != len(self.labels):
            raise ValueError(f"{len(self.boxes)} boxes but {len(self.labels)} labels")


def keep_valid_boxes(boxes: np.ndarray, labels: list[str], height: int, width: int
                     ) -> tuple[np.ndarray, list[str]]:
    """Clip [G, 4] xyxy boxes to the image and drop those thinner than MIN_BOX_SIDE pixels."""
    b = np.asarray(boxes, dtype=np.float32).reshape(-1, 4).copy()
    b[:, [0, 2]] = b[:, [0, 2]].clip(0, width)
    b[:, [1, 3]] = b[:, [1, 3]].clip(0, height)
    keep = ((b[:, 2] - b[:, 0]) >= MIN_BOX_SIDE) & ((b[:, 3] - b[:, 1]) >= MIN_BOX_SIDE)
    return b[keep], [lab for lab, k in zip(labels, keep) if k]


SHAPES = ("rectangle", "ellipse", "triangle")
COLOURS = ((220, 40, 40), (40, 180, 60), (40, 80, 220), (230, 200, 40), (200, 60, 200), (40, 200, 210))


def synthetic_class_names() -> list[str]:
    """The 18 synthetic instances: one per (shape, colour)."""
    return [f"{s}_{i}" for s in SHAPES for i in range(len(COLOURS))]


def synthetic_frames(n: int, seed: int, size: tuple[int, int] = (240, 320), max_objects: int = 4,
                     classes: list[str] | None = None) -> Iterator[LabelledFrame]:
    """Coloured shapes on noise with their visible boxes.

    Args:
        n: frames; size: (H, W) pixels; max_objects: shapes per frame (1..max_objects);
        classes: restrict to these names of :func:`synthetic_class_names` (e.g. a held-out split).
    Yields:
        LabelledFrame with source "synthetic"; boxes are the extents of each shape's visible pixels.
    """
    names = classes if classes is not None else synthetic_class_names()
    unknown = set(names) - set(synthetic_class_names())
    if unknown or not names:
        raise ValueError(f"unknown synthetic classes {sorted(unknown)}" if unknown else "classes is empty")
    rng = np.random.default_rng(seed)
    h, w = size
    for i in range(n):
        img: np.ndarray = rng.integers(60, 200, size=(h, w, 3), dtype=np.uint8)
        img = cv2.GaussianBlur(img, (0, 0), 3.0)
        owner = np.full((h, w), -1, dtype=np.int32)  # which shape owns each pixel (later shapes occlude)
        labels: list[str] = []
        for k in range(int(rng.integers(1, max_objects + 1))):
            name = names[int(rng.integers(len(names)))]
            shape, colour = name.rsplit("_", 1)
            side = float(rng.uniform(16, min(h, w) * 0.6))
            aspect = float(rng.uniform(0.5, 2.0))
            bw, bh = side * np.sqrt(aspect), side / np.sqrt(aspect)
            cx, cy = rng.uniform(0, w), rng.uniform(0, h)
            mask = np.zeros((h, w), dtype=np.uint8)
            if shape == "rectangle":
                cv2.rectangle(mask, (int(cx - bw / 2), int(cy - bh / 2)), (int(cx + bw / 2), int(cy + bh / 2)), 1, -1)
            elif shape == "ellipse":
                cv2.ellipse(mask, (int(cx), int(cy)), (int(bw / 2), int(bh / 2)), 0, 0, 360, 1, -1)
            else:
                pts = np.array([[cx, cy - bh / 2], [cx - bw / 2, cy + bh / 2], [cx + bw / 2, cy + bh / 2]], np.int32)
                cv2.fillPoly(mask, [pts], 1)
            col = np.array(COLOURS[int(colour)], dtype=np.int16) + rng.integers(-20, 21, size=3)
            img[mask > 0] = col.clip(0, 255).astype(np.uint8)
            owner[mask > 0] = k
            labels.append(name)
        boxes, kept = [], []
        for k, name in enumerate(labels):
            ys, xs = np.nonzero(owner == k)
            if len(xs) >= 30:
                boxes.append([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1])
                kept.append(name)
        b, lab = keep_valid_boxes(np.array(boxes, dtype=np.float32), kept, h, w)
        yield LabelledFrame(img, b, lab, "synthetic", scene=i)


@dataclass
class TrunkCache:
    """Frozen trunk features of N same-sized frames.

    levels: {level: Tensor[N, C, h, w] float16}; image_sizes: N (H, W); boxes: N Tensor[G, 4] float32;
    labels: N lists of instance names; sources: N scene kinds; scenes: N scene indices.
    """

    levels: OrderedDict[str, Tensor]
    image_sizes: list[tuple[int, int]]
    boxes: list[Tensor]
    labels: list[list[str]]
    sources: list[str]
    scenes: list[int]

    def __len__(self) -> int:
        return len(self.image_sizes)

    @property
    def num_scenes(self) -> int:
        """Distinct (source, scene) pairs."""
        return len(set(zip(self.sources, self.scenes)))

    def batch(self, indices: list[int]) -> tuple[OrderedDict[str, Tensor], list[tuple[int, int]]]:
        """Float32 trunk features {level: Tensor[B, C, h, w]} and sizes of the frames ``indices``."""
        idx = torch.as_tensor(indices, dtype=torch.long)
        return (OrderedDict((k, v.index_select(0, idx).float()) for k, v in self.levels.items()),
                [self.image_sizes[i] for i in indices])

    def save(self, path: Path) -> None:
        buf = io.BytesIO()
        torch.save({"levels": dict(self.levels), "image_sizes": self.image_sizes, "boxes": self.boxes,
                    "labels": self.labels, "sources": self.sources, "scenes": self.scenes}, buf)
        atomic_write_bytes(Path(path), buf.getvalue())

    @classmethod
    def load(cls, path: Path) -> TrunkCache:
        d = torch.load(Path(path), map_location="cpu", weights_only=True)
        return cls(OrderedDict(d["levels"]), [tuple(s) for s in d["image_sizes"]], d["boxes"], d["labels"],
                   d["sources"], [int(s) for s in d["scenes"]])


@torch.no_grad()
def build_cache(frames: Iterable[LabelledFrame], backbone: EfficientNetLite0Backbone, size_divisible: int,
                total: int | None = None, batch_size: int = 8, desc: str = "caching trunk features") -> TrunkCache:
    """Run the frozen backbone once over ``frames`` (all of one size) and keep float16 features."""
    chunks: dict[str, list[Tensor]] = {lv: [] for lv in backbone.levels}
    sizes: list[tuple[int, int]] = []
    boxes: list[Tensor] = []
    labels: list[list[str]] = []
    sources: list[str] = []
    scenes: list[int] = []
    pending: list[LabelledFrame] = []

    def flush() -> None:
        x = images_to_tensor([f.image for f in pending])
        h, w = x.shape[-2:]
        ph, pw = padded_size(h, w, size_divisible)
        feats = backbone(F.pad(x, (0, pw - w, 0, ph - h)))
        for lv, t in feats.items():
            chunks[lv].append(t.to(torch.float16))
        for f in pending:
            sizes.append((int(h), int(w)))
            boxes.append(torch.from_numpy(f.boxes.copy()))
            labels.append(list(f.labels))
            sources.append(f.source)
            scenes.append(f.scene)
        pending.clear()

    shape = None
    for frame in tqdm(frames, total=total, desc=desc, unit="frame"):
        if shape is None:
            shape = frame.image.shape
        elif frame.image.shape != shape:
            raise ValueError(f"all cached frames must have one size; got {frame.image.shape} after {shape}")
        pending.append(frame)
        if len(pending) == batch_size:
            flush()
    if pending:
        flush()
    if not sizes:
        raise ValueError("no frames to cache")
    return TrunkCache(OrderedDict((lv, torch.cat(c)) for lv, c in chunks.items()), sizes, boxes, labels, sources,
                      scenes)


def box_size_summary(cache: TrunkCache) -> dict[str, float]:
    """Median / 5th percentile of sqrt(box area) in pixels, and boxes per frame."""
    b = torch.cat([x.reshape(-1, 4) for x in cache.boxes]) if cache.boxes else torch.zeros((0, 4))
    if len(b) == 0:
        return {"boxes": 0}
    side = ((b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])).sqrt()
    return {"boxes": len(b), "boxes_per_frame": len(b) / len(cache), "side_p5_px": float(side.quantile(0.05)),
            "side_median_px": float(side.median()), "side_p95_px": float(side.quantile(0.95))}


@dataclass(frozen=True)
class SimSceneConfig:
    """How frames are sampled from the simulator.

    frames_per_scene: frames rendered per scene; steps_between: simulator steps (1/30 s each) between two
    rendered frames, so consecutive frames differ; table_cameras: cameras rendered in table-top scenes
    (the exploration sees the table from the head and the chest); shifted_tables: share of the training
    table scenes drawn with the factors ``table_shift`` on (the rest are plain tables).
    """

    width: int = 320
    height: int = 240
    frames_per_scene: int = 8
    steps_between: int = 4
    table_cameras: tuple[str, ...] = ("head", "torso")
    objects_per_table: tuple[int, int] = (3, 6)
    shifted_tables: float = 0.5
    table_shift: tuple[str, ...] = PRETRAIN_TABLE_SHIFT

    def __post_init__(self) -> None:
        if min(self.width, self.height, self.frames_per_scene, self.steps_between) <= 0:
            raise ValueError("width, height, frames_per_scene and steps_between must be positive")
        if not 0.0 <= self.shifted_tables <= 1.0:
            raise ValueError(f"shifted_tables must be in [0, 1], got {self.shifted_tables}")
        if not 1 <= self.objects_per_table[0] <= self.objects_per_table[1]:
            raise ValueError(f"objects_per_table must be (lo, hi) with 1 <= lo <= hi, got {self.objects_per_table}")


def _camera_frames(frame, cameras: tuple[str, ...], allowed: set[str], source: str, scene: int,
                   require_box: bool) -> Iterator[LabelledFrame]:
    """LabelledFrames of the given cameras of one simulator Frame; a camera view showing an object
    outside ``allowed`` is skipped, so pre-training never sees a test object."""
    for cam in cameras:
        cf = frame.cameras[cam]
        if any(g.label not in allowed for g in cf.gt):
            continue
        h, w = cf.rgb.shape[:2]
        boxes, labels = keep_valid_boxes(np.array([g.box for g in cf.gt], dtype=np.float32),
                                         [g.label for g in cf.gt], h, w)
        if require_box and len(boxes) == 0:
            continue
        yield LabelledFrame(np.ascontiguousarray(cf.rgb), boxes, labels, source, scene)


def _random_exploration_pose(sim, rng: np.random.Generator, spread: float = 0.5) -> None:
    """Drive the robot's joints to a random pose within ``spread`` of each joint's range around its centre."""
    targets = {}
    for name, (lo, hi) in sim.joint_limits.items():
        mid, half = (lo + hi) / 2.0, (hi - lo) / 2.0 * spread
        targets[name] = float(rng.uniform(mid - half, mid + half))
    sim.set_joint_targets(targets)


def sim_frames(sim, kind: str, names: list[str], n: int, seed: int, config: SimSceneConfig = SimSceneConfig(),
               motions: tuple[str, ...] | None = None, groups: list[tuple[int, str]] | None = None,
               shift: tuple[str, ...] | None = None) -> Iterator[LabelledFrame]:
    """Up to ``n`` labelled frames of hand-held or table-top scenes of the instances ``names``.

    Args:
        sim: an ``r1det.sim.Simulator``.
        kind: "handheld" (one object per scene, cycling over ``names``, head camera) or "table"
            (``objects_per_table`` random objects of ``names`` per scene, or the test groups' own
            arrangements when ``groups`` lists (group, arrangement) pairs; head and torso cameras).
        motions: hand-held motions to cycle through (default: all of r1det.sim.MOTIONS).
        shift: table shift factors of every table scene; None: ``config.table_shift`` on a
            ``config.shifted_tables`` share of the scenes (drawn from a stream of its own), plain tables otherwise.
    """
    from r1det.sim import MOTIONS

    if kind not in ("handheld", "table"):
        raise ValueError(f"kind must be 'handheld' or 'table', got {kind!r}")
    if not names:
        raise ValueError("names is empty")
    allowed = set(names)
    rng = np.random.default_rng(seed)
    shift_rng = np.random.default_rng([seed, 7])  # its own stream: the share leaves the scenes' objects as they were
    motions = tuple(motions) if motions else MOTIONS
    produced = scene = 0
    max_scenes = 10 + 4 * n  # a scene that yields nothing (object out of view) must not loop forever
    while produced < n:
        if scene >= max_scenes:
            raise RuntimeError(f"{kind} scenes of {len(names)} instances gave only {produced} of {n} labelled frames")
        if kind == "handheld":
            sim.scene_handheld(names[scene % len(names)], motion=motions[(scene // len(names)) % len(motions)],
                               seed=seed * 100_003 + scene)
            cameras: tuple[str, ...] = ("head",)
        else:
            factors = shift if shift is not None else (
                config.table_shift if shift_rng.random() < config.shifted_tables else ())
            if groups:
                group, arrangement = groups[scene % len(groups)]
                sim.scene_table(group, arrangement, seed=seed * 100_003 + scene, shift=factors)
            else:
                lo, hi = config.objects_per_table
                k = min(len(names), int(rng.integers(lo, hi + 1)))
                objects = [str(o) for o in rng.choice(names, size=k, replace=False)]
                sim.scene_table(int(rng.integers(5)), str(rng.choice(["A", "B"])), objects=objects,
                                seed=seed * 100_003 + scene, shift=factors)
            cameras = config.table_cameras
        for j in range(config.frames_per_scene):
            if kind == "table" and j % 4 == 0:
                _random_exploration_pose(sim, rng)
            for _ in range(config.steps_between):
                sim.step()
            for lf in _camera_frames(sim.render(cameras=cameras), cameras, allowed, kind, scene,
                                     require_box=(kind == "handheld")):
                yield lf
                produced += 1
                if produced >= n:
                    return
        scene += 1
