"""Proposal recall: the fraction of ground-truth boxes covered by at least one proposal, per list of
proposals (:func:`proposal_recall`) or for a trained stage over a trunk cache (:func:`cache_recall`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
from torch import Tensor
from torchvision.ops import box_iou
from tqdm import tqdm

if TYPE_CHECKING:
    from r1det.detection.offline.stage import OfflineStage
    from r1det.detection.pretrain.data import TrunkCache


@dataclass(frozen=True)
class RecallResult:
    """hits: ground-truth boxes matched by a proposal with IoU >= threshold; total: ground-truth boxes."""

    hits: int
    total: int

    @property
    def recall(self) -> float:
        """hits / total; NaN when there is no ground truth."""
        return self.hits / self.total if self.total else float("nan")

    def __add__(self, other: RecallResult) -> RecallResult:
        return RecallResult(self.hits + other.hits, self.total + other.total)


def proposal_recall(proposals: list[Tensor], gt_boxes: list[Tensor], iou_threshold: float = 0.5,
                    top_n: int = 300) -> RecallResult:
    """Recall of the first ``top_n`` proposals of each image.

    Args:
        proposals: per image Tensor[R, 4] xyxy pixels, best first (R may be 0).
        gt_boxes: per image Tensor[G, 4] xyxy pixels (G may be 0).
        iou_threshold: a ground-truth box counts as found if some proposal has IoU >= this with it.
        top_n: proposals considered per image.
    Returns:
        RecallResult over all images (each gt box counted once).
    """
    if len(proposals) != len(gt_boxes):
        raise ValueError(f"got {len(proposals)} proposal sets for {len(gt_boxes)} ground-truth sets")
    if not 0.0 < iou_threshold <= 1.0 or top_n <= 0:
        raise ValueError("expected 0 < iou_threshold <= 1 and top_n > 0")
    hits = total = 0
    for i, (p, g) in enumerate(zip(proposals, gt_boxes)):
        for name, t in (("proposals", p), ("gt_boxes", g)):
            if t.ndim != 2 or t.shape[1] != 4:
                raise ValueError(f"{name}[{i}] is expected to be Tensor[N, 4], got shape {tuple(t.shape)}")
        total += len(g)
        if len(g) == 0 or len(p) == 0:
            continue
        iou = box_iou(g.float(), p[:top_n].float())  # [G, R]
        hits += int((iou.max(dim=1).values >= iou_threshold).sum())
    return RecallResult(hits, total)


@torch.no_grad()
def cache_recall(stage: OfflineStage, cache: TrunkCache, iou: float, top_n: int, desc: str) -> RecallResult:
    """Proposal recall of ``stage`` over the frames of ``cache``."""
    stage.eval()
    result = RecallResult(0, 0)
    for s in tqdm(range(0, len(cache), 8), desc=desc, unit="batch"):
        idx = list(range(s, min(s + 8, len(cache))))
        trunk, sizes = cache.batch(idx)
        _, proposals = stage.propose(trunk, sizes)
        result = result + proposal_recall(proposals, [cache.boxes[i] for i in idx], iou, top_n)
    return result
