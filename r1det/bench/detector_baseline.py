"""The baseline a user would otherwise run: torchvision Faster R-CNN fine-tuned end to end on the same frames.

Same EfficientNet-Lite0 ImageNet weights; the last backbone blocks (``trainable_from`` on, i.e. the
stride-16 112-channel stage and both stride-32 stages by default), the neck, the RPN and the box head
are trained, all initialised from the shipped off-line stage (``faster_rcnn.build_faster_rcnn``); the
box predictor over the benchmark's classes is new (random init). BatchNorm keeps the ImageNet statistics
(the trunk stays in eval mode), as torchvision's detection fine-tuning does with frozen BatchNorm.
Training is time-budgeted: the clock counts training iterations only, and the model is evaluated on the
held-out frames at fixed points of that clock and at the end of every epoch.
"""

from __future__ import annotations

import functools
import math
import operator
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor
from tqdm import tqdm

from r1det.bench.faster_rcnn import build_faster_rcnn
from r1det.detection.offline.backbone import EfficientNetLite0Backbone
from r1det.detection.offline.stage import OfflineStage
from r1det.detection.pretrain.data import LabelledFrame

__all__ = ["BaselineConfig", "CurvePoint", "BaselineResult", "PartlyTrainableTrunk", "finetune", "time_to_reach",
           "last_miss"]

#: Detections of one image: (boxes float32 [K, 4] xyxy pixels, scores [K], K labels).
Dets = tuple[np.ndarray, np.ndarray, list[str]]


@dataclass(frozen=True)
class BaselineConfig:
    """Fine-tuning settings.

    budget_s: training seconds (iterations only, evaluation excluded). max_epochs: 0 = until the budget.
    evals: evaluation points spread evenly over the budget (besides epoch ends and the end of training).
    target_map: stop as soon as an evaluation reaches this mAP (None: train for the whole budget).
    lr: SGD learning rate (momentum 0.9) for batches of ``batch_size`` images, linear warm-up over
        ``warmup_iters``; 0.01 for 4 images is torchvision's detection recipe (0.02 for 16) scaled up a
        little because the new predictor starts from scratch.
    trainable_from: index of the first EfficientNet-Lite0 block that is trained (0..15; 16 = trunk frozen).
    """

    budget_s: float = 1800.0
    max_epochs: int = 0
    evals: int = 6
    target_map: float | None = None
    batch_size: int = 4
    lr: float = 0.01
    momentum: float = 0.9
    weight_decay: float = 1e-4
    warmup_iters: int = 50
    clip_grad_norm: float = 10.0
    trainable_from: int = 8
    seed: int = 0

    def __post_init__(self) -> None:
        if not (self.budget_s > 0 and self.lr > 0 and self.weight_decay >= 0 and self.clip_grad_norm > 0):
            raise ValueError("expected budget_s > 0, lr > 0, weight_decay >= 0 and clip_grad_norm > 0")
        if self.max_epochs < 0 or self.evals < 0 or self.batch_size < 1 or self.warmup_iters < 0:
            raise ValueError("expected max_epochs >= 0, evals >= 0, batch_size >= 1 and warmup_iters >= 0")
        if not 0 <= self.trainable_from <= 16:
            raise ValueError(f"trainable_from must be a block index 0..16, got {self.trainable_from}")
        if self.target_map is not None and not 0.0 <= self.target_map <= 1.0:
            raise ValueError(f"target_map must be in [0, 1] or None, got {self.target_map}")


@dataclass(frozen=True)
class CurvePoint:
    """One evaluation: training seconds so far, epochs so far (fraction), iterations, held-out mAP."""

    train_s: float
    epoch: float
    iterations: int
    map: float


TARGET_REACHED = "target reached"
"""``BaselineResult.stopped_because`` when training stopped at the target mAP (``--baseline-until-falkon``)."""


@dataclass(frozen=True)
class BaselineResult:
    curve: list[CurvePoint]
    ap_per_class: dict[str, float]  # of the best evaluation
    trainable_parameters: int
    total_parameters: int
    stopped_because: str  # TARGET_REACHED, "budget", "max epochs"


class PartlyTrainableTrunk(EfficientNetLite0Backbone):
    """EfficientNet-Lite0 trunk whose blocks from ``trainable_from`` on get gradients.

    The earlier blocks run under ``no_grad`` (nothing to train there, and it saves their activations);
    BatchNorm stays in eval mode (inherited ``train``). Output as the parent: {level: Tensor[B, C, h, w]}.
    """

    def __init__(self, levels: tuple[str, ...], trainable_from: int) -> None:
        super().__init__(levels)
        self.trainable_from = int(trainable_from)
        for idx, block in enumerate(self.net._blocks):
            if idx >= self.trainable_from:
                for p in block.parameters():
                    p.requires_grad_(True)

    def forward(self, x: Tensor) -> OrderedDict[str, Tensor]:  # the parent's forward is all no_grad
        return self.run_trunk(x, grad_from=self.trainable_from)


def _to_input(frame: LabelledFrame) -> Tensor:
    """uint8 [H, W, 3] -> float [3, H, W] in 0..1 (torchvision detection input)."""
    return torch.from_numpy(frame.image).permute(2, 0, 1).float().div_(255.0)


def _targets(frames: Sequence[LabelledFrame], class_index: dict[str, int]) -> list[dict[str, Tensor]]:
    return [{"boxes": torch.from_numpy(f.boxes).float().reshape(-1, 4),
             "labels": torch.tensor([class_index[n] for n in f.labels], dtype=torch.int64)} for f in frames]


@torch.no_grad()
def predict(model, frames: Sequence[LabelledFrame], classes: Sequence[str], batch_size: int = 4,
            desc: str = "baseline eval") -> list[Dets]:
    """Detections of the Faster R-CNN on each frame; label index i (1-based) is ``classes[i - 1]``."""
    model.eval()
    out: list[Dets] = []
    for start in tqdm(range(0, len(frames), batch_size), desc=desc, unit="batch", mininterval=2, leave=False):
        chunk = frames[start:start + batch_size]
        for det in model([_to_input(f) for f in chunk]):
            out.append((det["boxes"].numpy(), det["scores"].numpy(), [classes[int(i) - 1] for i in det["labels"]]))
    return out


def time_to_reach(curve: Sequence[CurvePoint], target: float) -> float | None:
    """Training seconds of the first evaluation with mAP >= target, or None if none reached it.

    Evaluations are discrete, so the true time lies between :func:`last_miss` and this value.
    """
    for p in curve:
        if p.map >= target:
            return p.train_s
    return None


def last_miss(curve: Sequence[CurvePoint], target: float) -> float:
    """Training seconds of the last evaluation below ``target`` before the first one that reached it
    (of the whole curve when none reached it); 0.0 when the first evaluation already reached it."""
    miss = 0.0
    for p in curve:
        if p.map >= target:
            break
        miss = p.train_s
    return miss


class _FineTuning:
    """State of one fine-tuning run: the model, its optimiser, the clock and the evaluation curve."""

    def __init__(self, stage: OfflineStage, train: Sequence[LabelledFrame], heldout: Sequence[LabelledFrame],
                 classes: Sequence[str], score: Callable[[list[Dets]], tuple[float, dict[str, float]]],
                 config: BaselineConfig) -> None:
        self.train, self.heldout, self.classes, self.score, self.config = train, heldout, list(classes), score, config
        self.class_index = {c: i + 1 for i, c in enumerate(classes)}
        torch.manual_seed(config.seed)
        trunk = PartlyTrainableTrunk(stage.config.roi.featmap_names, config.trainable_from)
        self.model = build_faster_rcnn(stage, num_classes=len(classes) + 1, trunk=trunk)
        self.params = [p for p in self.model.parameters() if p.requires_grad]
        self.opt = torch.optim.SGD(self.params, lr=config.lr, momentum=config.momentum,
                                   weight_decay=config.weight_decay)
        self.iters_per_epoch = math.ceil(len(train) / config.batch_size)
        self.train_s = 0.0
        self.iterations = 0
        self.curve: list[CurvePoint] = []
        self.best_aps: dict[str, float] = {}

    def batches(self, rng: np.random.Generator) -> list[list[LabelledFrame]]:
        """One epoch: the training frames shuffled, in batches of ``batch_size``."""
        order = rng.permutation(len(self.train))
        size = self.config.batch_size
        return [[self.train[i] for i in order[b:b + size]] for b in range(0, len(order), size)]

    def step(self, batch: list[LabelledFrame]) -> float:
        """One SGD iteration (warm-up learning rate, clipped gradients); adds its wall time to the clock."""
        cfg = self.config
        t0 = time.perf_counter()
        self.model.train()
        warm = min(1.0, (self.iterations + 1) / cfg.warmup_iters) if cfg.warmup_iters else 1.0
        for g in self.opt.param_groups:
            g["lr"] = cfg.lr * warm
        losses = self.model([_to_input(f) for f in batch], _targets(batch, self.class_index))
        # reduce, not sum(): the same additions without sum's int 0 start, so the type stays Tensor
        loss: torch.Tensor = functools.reduce(operator.add, losses.values())
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.params, cfg.clip_grad_norm)
        self.opt.step()
        self.train_s += time.perf_counter() - t0
        self.iterations += 1
        return float(loss.item())

    def evaluate(self) -> bool:
        """Score the model on the held-out frames and record the point; True once the target is reached."""
        m, aps = self.score(predict(self.model, self.heldout, self.classes))
        if not self.curve or m > max(p.map for p in self.curve):
            self.best_aps = dict(aps)
        epoch = self.iterations / self.iters_per_epoch
        self.curve.append(CurvePoint(self.train_s, epoch, self.iterations, float(m)))
        tqdm.write(f"baseline: {self.train_s:.0f} s of training, epoch {epoch:.2f}: held-out mAP {m:.3f}")
        return self.config.target_map is not None and m >= self.config.target_map

    def run(self) -> str:
        """Train until the target, the budget or the epoch cap; returns why it stopped. The iteration
        that crosses the budget is finished (and counted)."""
        cfg = self.config
        checkpoints = [cfg.budget_s * (k + 1) / (cfg.evals + 1) for k in range(cfg.evals)]
        rng = np.random.default_rng(cfg.seed)
        epoch = 0
        with tqdm(total=round(cfg.budget_s), desc="baseline fine-tune", unit="s", mininterval=2) as bar:
            while True:
                for batch in self.batches(rng):
                    loss = self.step(batch)
                    bar.update(max(0, min(round(self.train_s), bar.total) - bar.n))
                    bar.set_postfix(loss=f"{loss:.3f}", epoch=f"{self.iterations / self.iters_per_epoch:.2f}",
                                    refresh=False)
                    if self.train_s >= cfg.budget_s:
                        self.evaluate()
                        return "budget"
                    if checkpoints and self.train_s >= checkpoints[0]:
                        checkpoints = [c for c in checkpoints if c > self.train_s]
                        if self.evaluate():
                            return TARGET_REACHED
                epoch += 1
                if self.evaluate():
                    return TARGET_REACHED
                if cfg.max_epochs and epoch >= cfg.max_epochs:
                    return "max epochs"


def finetune(stage: OfflineStage, train: Sequence[LabelledFrame], heldout: Sequence[LabelledFrame],
             classes: Sequence[str], score: Callable[[list[Dets]], tuple[float, dict[str, float]]],
             config: BaselineConfig) -> BaselineResult:
    """Fine-tune a Faster R-CNN on ``train`` and evaluate it along the way.

    Args:
        stage: the off-line stage whose neck, RPN and box head initialise the model (copied, not changed).
        train: frames with boxes labelled by names in ``classes``.
        heldout: evaluation frames. score: maps the detections on ``heldout`` (same order) to
            (mAP, AP per class), as the caller scores the on-line detector.
    Returns:
        BaselineResult; the curve always holds at least one point (the end of training).
    """
    if not train:
        raise ValueError("the baseline needs at least one training frame")
    unknown = {n for f in train for n in f.labels} - set(classes)
    if unknown:
        raise ValueError(f"training frames have labels {sorted(unknown)} that are not in classes")
    run = _FineTuning(stage, train, heldout, classes, score, config)
    stopped = run.run()
    total = sum(p.numel() for p in run.model.parameters())
    return BaselineResult(run.curve, run.best_aps, int(sum(p.numel() for p in run.params)), int(total), stopped)
