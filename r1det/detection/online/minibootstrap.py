"""Minibootstrap: approximate hard-negative mining for one FALKON classifier (Maiettini et al. 2019).

The negatives of a class are split into a few batches. A classifier is trained on the positives and
the first batch; each further batch is scored, its hard negatives (score > ``hard_threshold``) join
the cache, the classifier is retrained on positives + cache, and the cache's easy negatives
(score < ``easy_threshold``) are evicted, as in R-CNN's hard-negative mining but with a fixed,
small number of retrainings so that a class trains in seconds. Labels are +1 / -1.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torchvision.ops import box_iou

from r1det.detection.online.config import FalkonConfig, MinibootstrapConfig
from r1det.detection.online.falkon import Falkon, GaussianKernel

__all__ = ["negative_mask", "select_centres", "MinibootstrapResult", "Minibootstrap"]


def negative_mask(proposals: torch.Tensor, gt_boxes: torch.Tensor, iou_threshold: float = 0.3) -> torch.Tensor:
    """Which proposals are negatives of a class.

    Args:
        proposals: Tensor[R, 4] xyxy pixels (R may be 0).
        gt_boxes: Tensor[G, 4] xyxy pixels, the class's ground truth in the same image (G may be 0:
            then every proposal is a negative).
        iou_threshold: a negative has IoU < this with every GT box.
    Returns:
        BoolTensor[R].
    """
    if proposals.ndim != 2 or proposals.shape[1] != 4 or gt_boxes.ndim != 2 or gt_boxes.shape[1] != 4:
        raise ValueError(f"boxes are expected as [N, 4], got {tuple(proposals.shape)} and {tuple(gt_boxes.shape)}")
    if gt_boxes.shape[0] == 0 or proposals.shape[0] == 0:
        return torch.ones(proposals.shape[0], dtype=torch.bool, device=proposals.device)
    iou = box_iou(proposals.float(), gt_boxes.float().to(proposals.device))  # [R, G]
    return iou.max(dim=1).values < iou_threshold


def select_centres(
    positives: torch.Tensor, negatives: torch.Tensor, n_centres: int, generator: torch.Generator
) -> torch.Tensor:
    """Nyström centres: up to ``n_centres // 2`` positives and up to ``n_centres - n_centres // 2``
    negatives, sampled uniformly without replacement (fewer when there are fewer points).

    Args:
        positives: Tensor[P, D]. negatives: Tensor[Q, D].
    Returns:
        Tensor[m, D], m = min(P, M // 2) + min(Q, M - M // 2).
    """
    half = n_centres // 2
    pos = positives[torch.randperm(positives.shape[0], generator=generator)[:half].to(positives.device)]
    neg = negatives[torch.randperm(negatives.shape[0], generator=generator)[: n_centres - half].to(negatives.device)]
    return torch.cat([pos, neg])


@dataclass
class MinibootstrapResult:
    """Outcome of Minibootstrap.

    Attributes:
        classifier: the final FALKON classifier (score > 0 means the class).
        hard_negative_indices: LongTensor[K], rows of the given negatives in the final cache.
        cache_sizes: cache size after each batch (length = batches used).
        n_batches: batches actually used (fewer than configured when negatives run out).
    """

    classifier: Falkon
    hard_negative_indices: torch.Tensor
    cache_sizes: list[int]
    n_batches: int


class Minibootstrap:
    """Trains one binary classifier with Minibootstrap.

    Args:
        config: batches, thresholds and the FALKON configuration.
    """

    def __init__(self, config: MinibootstrapConfig | None = None) -> None:
        self.config = config or MinibootstrapConfig()

    def fit(self, positives: torch.Tensor, negatives: torch.Tensor) -> MinibootstrapResult:
        """Train on positives Tensor[P, D] (P >= 1) and candidate negatives Tensor[Q, D] (Q >= 1),
        float32/float64 on any device. Only the first ``n_batches * batch_size`` negatives of a
        seeded shuffle are used."""
        self._check_inputs(positives, negatives)
        gen = torch.Generator().manual_seed(self.config.seed)
        batches = self.split_batches(negatives.shape[0], gen)
        cache = batches[0].to(negatives.device)  # indices into negatives
        model = self.train_step(positives, negatives[cache], gen)
        sizes = [int(cache.numel())]
        for batch in batches[1:]:
            batch = batch.to(negatives.device)
            cache = torch.cat([cache, self.hard_indices(model, negatives, batch)])
            if cache.numel() == 0:  # nothing hard left: retraining on positives alone would be worse
                sizes.append(0)
                continue
            model = self.train_step(positives, negatives[cache], gen)
            cache = self.evict_easy(model, negatives, cache, n_positives=positives.shape[0])
            sizes.append(int(cache.numel()))
        return MinibootstrapResult(model, cache.cpu(), sizes, len(batches))

    def _check_inputs(self, positives: torch.Tensor, negatives: torch.Tensor) -> None:
        for name, x in (("positives", positives), ("negatives", negatives)):
            if not isinstance(x, torch.Tensor) or x.ndim != 2 or x.shape[0] == 0:
                raise ValueError(f"{name} are expected to be a tensor [N, D] with N >= 1, got {getattr(x, 'shape', x)}")
        if positives.shape[1] != negatives.shape[1] or positives.dtype != negatives.dtype:
            raise ValueError(
                "positives and negatives are expected to share D and dtype, "
                f"got {tuple(positives.shape)} {positives.dtype}"
                f" and {tuple(negatives.shape)} {negatives.dtype}"
            )

    def split_batches(self, n_negatives: int, generator: torch.Generator) -> list[torch.Tensor]:
        """Shuffle ``range(n_negatives)`` and cut it into at most ``n_batches`` batches of ``batch_size``."""
        cfg = self.config
        order = torch.randperm(n_negatives, generator=generator)[: cfg.n_batches * cfg.batch_size]
        return list(order.split(cfg.batch_size))

    def train_step(self, positives: torch.Tensor, negatives: torch.Tensor, generator: torch.Generator) -> Falkon:
        """Fit FALKON on positives (+1) and negatives (-1) with half/half centres."""
        fcfg: FalkonConfig = self.config.falkon
        centres = select_centres(positives, negatives, fcfg.n_centres, generator)
        X = torch.cat([positives, negatives])
        Y = torch.cat([
            torch.ones(positives.shape[0], dtype=X.dtype, device=X.device),
            -torch.ones(negatives.shape[0], dtype=X.dtype, device=X.device),
        ])
        kernel = GaussianKernel(fcfg.sigma, fcfg.options.block_rows)
        return Falkon(kernel, fcfg.penalty, centres=centres, maxiter=fcfg.max_iter, options=fcfg.options).fit(X, Y)

    def hard_indices(self, model: Falkon, negatives: torch.Tensor, batch: torch.Tensor) -> torch.Tensor:
        """Indices of ``batch`` whose score is above ``hard_threshold``."""
        scores = model.predict(negatives[batch])
        return batch[scores > self.config.hard_threshold]

    def evict_easy(
        self, model: Falkon, negatives: torch.Tensor, cache: torch.Tensor, n_positives: int | None = None
    ) -> torch.Tensor:
        """Drop cached indices whose score is below ``easy_threshold``.

        When ``model`` was just trained on ``positives + negatives[cache]`` (pass ``n_positives``),
        its fitted values are the cache's scores, so no kernel is recomputed.
        """
        fitted = model.fitted_values_
        if n_positives is not None and fitted is not None and fitted.shape[0] == n_positives + cache.numel():
            scores = fitted[n_positives:]
        else:
            scores = model.predict(negatives[cache])
        return cache[scores >= self.config.easy_threshold]
