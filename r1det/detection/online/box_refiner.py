"""RLS bounding-box refiner of one class (R-CNN's box regression, solved in closed form).

Targets are R-CNN's ``(dx, dy, dw, dh)`` of the matched ground truth relative to a proposal, whitened
with their mean and standard deviation; a ridge regression (penalty ``lambda``, unpenalised bias)
maps features to whitened targets. Boxes are xyxy in continuous pixel coordinates (width = x2 - x1,
no +1), as in torchvision.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torchvision.ops import box_iou

from r1det.detection.online.config import RefinerConfig

__all__ = ["encode_boxes", "decode_boxes", "match_regression_samples", "BoxRefiner"]

# torchvision's BoxCoder clamps dw/dh at log(1000/16) so that exp() cannot explode.
_DELTA_CLIP = math.log(1000.0 / 16)


def _check_boxes(name: str, boxes: torch.Tensor) -> None:
    if not isinstance(boxes, torch.Tensor) or boxes.ndim != 2 or boxes.shape[1] != 4:
        raise ValueError(f"{name} is expected to be a tensor [N, 4] (x1, y1, x2, y2), "
                         f"got {getattr(boxes, 'shape', boxes)}")


def _centre_size(boxes: torch.Tensor) -> tuple[torch.Tensor, ...]:
    w = boxes[:, 2] - boxes[:, 0]
    h = boxes[:, 3] - boxes[:, 1]
    return boxes[:, 0] + 0.5 * w, boxes[:, 1] + 0.5 * h, w, h


def encode_boxes(proposals: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """R-CNN deltas of targets w.r.t. proposals (torchvision's BoxCoder with weights 1, written here
    because ``BoxCoder`` lives in a private torchvision module).

    Args:
        proposals: Tensor[N, 4] xyxy, positive width and height. targets: Tensor[N, 4] xyxy.
    Returns:
        Tensor[N, 4] ``(dx, dy, dw, dh)`` = ((gx-px)/pw, (gy-py)/ph, log(gw/pw), log(gh/ph)).
    """
    _check_boxes("proposals", proposals)
    _check_boxes("targets", targets)
    px, py, pw, ph = _centre_size(proposals)
    gx, gy, gw, gh = _centre_size(targets)
    return torch.stack([(gx - px) / pw, (gy - py) / ph, torch.log(gw / pw), torch.log(gh / ph)], dim=1)


def decode_boxes(proposals: torch.Tensor, deltas: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`encode_boxes`; dw, dh clamped at log(1000/16).

    Args:
        proposals: Tensor[N, 4] xyxy. deltas: Tensor[N, 4].
    Returns:
        Tensor[N, 4] xyxy.
    """
    _check_boxes("proposals", proposals)
    _check_boxes("deltas", deltas)
    px, py, pw, ph = _centre_size(proposals)
    cx = px + deltas[:, 0] * pw
    cy = py + deltas[:, 1] * ph
    w = pw * torch.exp(deltas[:, 2].clamp(max=_DELTA_CLIP))
    h = ph * torch.exp(deltas[:, 3].clamp(max=_DELTA_CLIP))
    return torch.stack([cx - 0.5 * w, cy - 0.5 * h, cx + 0.5 * w, cy + 0.5 * h], dim=1)


def match_regression_samples(
    proposals: torch.Tensor, gt_boxes: torch.Tensor, iou_threshold: float = 0.6
) -> tuple[torch.Tensor, torch.Tensor]:
    """Proposals that overlap a GT box enough to learn its offset.

    Args:
        proposals: Tensor[R, 4] xyxy (R may be 0). gt_boxes: Tensor[G, 4] xyxy of one class (G may be 0).
        iou_threshold: minimum IoU with the best-matching GT.
    Returns:
        (indices LongTensor[K] into proposals, matched GT boxes Tensor[K, 4]).
    """
    _check_boxes("proposals", proposals)
    _check_boxes("gt_boxes", gt_boxes)
    if proposals.shape[0] == 0 or gt_boxes.shape[0] == 0:
        return torch.zeros(0, dtype=torch.long), torch.zeros(0, 4, dtype=proposals.dtype)
    best_iou, best_gt = box_iou(proposals.float(), gt_boxes.float()).max(dim=1)
    keep = torch.nonzero(best_iou >= iou_threshold).flatten()
    return keep, gt_boxes[best_gt[keep]].to(proposals.dtype)


class BoxRefiner:
    """Per-class ridge regression from features to whitened R-CNN deltas.

    Args:
        config: penalty and sample selection.
    """

    def __init__(self, config: RefinerConfig | None = None) -> None:
        self.config = config or RefinerConfig()
        self.weights: torch.Tensor | None = None  # [D + 1, 4] float32, last row is the bias
        self.target_mean: torch.Tensor | None = None  # [4]
        self.target_std: torch.Tensor | None = None  # [4]

    @property
    def fitted(self) -> bool:
        return self.weights is not None

    def fit(self, features: torch.Tensor, proposals: torch.Tensor, gt_boxes: torch.Tensor) -> BoxRefiner:
        """Fit on matched samples: row i pairs proposal i (with its features) with GT box i.

        To add "the GT itself" as a sample, include the GT box among the proposals (with its features).

        Args:
            features: Tensor[N, D]. proposals: Tensor[N, 4] xyxy. gt_boxes: Tensor[N, 4] xyxy.
        Returns:
            self.
        """
        _check_boxes("proposals", proposals)
        _check_boxes("gt_boxes", gt_boxes)
        n = features.shape[0] if features.ndim == 2 else -1
        if n < self.config.min_samples or proposals.shape[0] != n or gt_boxes.shape[0] != n:
            raise ValueError(
                f"features [N, D], proposals [N, 4] and gt_boxes [N, 4] with N >= {self.config.min_samples} "
                "are expected,"
                f" got {tuple(features.shape)}, {tuple(proposals.shape)}, {tuple(gt_boxes.shape)}"
            )
        targets = encode_boxes(proposals.double(), gt_boxes.double())  # [N, 4]
        mean = targets.mean(dim=0)
        std = targets.std(dim=0, unbiased=False) if n > 1 else torch.ones(4, dtype=targets.dtype)
        std = torch.where(std > 1e-6, std, torch.ones_like(std))  # constant target: no scaling
        # The Gram matrix is the O(N D^2) part: built in float32 (round-off ~1e-7 relative, far below
        # lambda = 1000), solved in float64.
        X = torch.cat([features.float(), torch.ones(n, 1)], dim=1)  # [N, D + 1]
        reg = torch.full((X.shape[1],), self.config.penalty, dtype=torch.float64)
        reg[-1] = 0.0  # the bias is not penalised
        gram = (X.T @ X).double() + torch.diag(reg)
        rhs = (X.T @ ((targets - mean) / std).float()).double()
        self.weights = torch.linalg.solve(gram, rhs).float()
        self.target_mean, self.target_std = mean.float(), std.float()
        return self

    def predict(
        self, features: torch.Tensor, proposals: torch.Tensor, image_size: tuple[int, int] | None = None
    ) -> torch.Tensor:
        """Refined boxes.

        Args:
            features: Tensor[K, D]. proposals: Tensor[K, 4] xyxy pixels (K may be 0).
            image_size: (width, height) in pixels to clip to, or None.
        Returns:
            Tensor[K, 4] xyxy pixels, float32.
        """
        if self.weights is None or self.target_mean is None or self.target_std is None:
            raise RuntimeError("BoxRefiner.predict called before fit")
        _check_boxes("proposals", proposals)
        d = self.weights.shape[0] - 1
        if features.ndim != 2 or features.shape != (proposals.shape[0], d):
            raise ValueError(f"features are expected to be [{proposals.shape[0]}, {d}], got {tuple(features.shape)}")
        w = self.weights.to(features.device)
        deltas = (features.float() @ w[:-1] + w[-1]) * self.target_std.to(w.device) + self.target_mean.to(w.device)
        boxes = decode_boxes(proposals.float(), deltas)
        if image_size is not None:
            boxes[:, 0::2] = boxes[:, 0::2].clamp(0, image_size[0])
            boxes[:, 1::2] = boxes[:, 1::2].clamp(0, image_size[1])
        return boxes

    def state_dict(self) -> dict[str, object]:
        if self.weights is None:
            raise RuntimeError("BoxRefiner.state_dict called before fit")
        return {"weights": self.weights, "target_mean": self.target_mean, "target_std": self.target_std}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        w, m, s = state.get("weights"), state.get("target_mean"), state.get("target_std")
        if (not (isinstance(w, torch.Tensor) and isinstance(m, torch.Tensor) and isinstance(s, torch.Tensor))
                or w.ndim != 2 or w.shape[1] != 4):
            raise ValueError("invalid BoxRefiner state: weights [D + 1, 4], target_mean [4], target_std [4] expected")
        self.weights, self.target_mean, self.target_std = w, m, s
