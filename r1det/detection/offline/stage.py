"""The trainable part of the off-line stage (neck + RPN + RoI head, and the trunk's last blocks where they are
tuned) working on frozen trunk features.

It takes the trunk's feature maps rather than images, so pre-training can cache the frozen backbone's
output once and train only this module on the cache (what makes it fit 2 CPU cores); the feature
extractor runs the same module behind the live backbone.
"""

from __future__ import annotations

import dataclasses
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import Tensor, nn
from torchvision.models.detection.image_list import ImageList

from r1det.detection.offline.backbone import LEVELS, EfficientNetLite0Backbone
from r1det.detection.offline.neck import Neck, NeckConfig
from r1det.detection.offline.roi_features import RoIHeadConfig, build_roi_heads
from r1det.detection.offline.rpn import RPNConfig, build_rpn
from r1det.detection.offline.trunk_tail import TUNABLE, TrunkTail
from r1det.detection.precision import head_input_dtype


@dataclass(frozen=True)
class OfflineStageConfig:
    """size_divisible: inputs are padded (bottom/right) to a multiple of this many pixels so that every
    level's stride is exact for the anchor generator (torchvision's GeneralizedRCNNTransform does the same).

    tuned_levels: trunk levels whose blocks the stage holds and trains (:mod:`~r1det.detection.offline.trunk_tail`,
    one of its ``TUNABLE`` sets); empty: the whole trunk stays the frozen ImageNet one."""

    neck: NeckConfig = field(default_factory=NeckConfig)
    rpn: RPNConfig = field(default_factory=RPNConfig)
    roi: RoIHeadConfig = field(default_factory=RoIHeadConfig)
    size_divisible: int = 32
    tuned_levels: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.tuned_levels and (tuple(self.tuned_levels) not in TUNABLE
                                  or not set(self.tuned_levels) <= set(self.roi.featmap_names)):
            raise ValueError(f"tuned_levels must be one of {TUNABLE} and pooled by the RoI head, "
                             f"got {self.tuned_levels}")
        if self.size_divisible <= 0 or self.size_divisible % max(LEVELS[n][2] for n in self.roi.featmap_names):
            raise ValueError("size_divisible must be a positive multiple of the largest stride, "
                             f"got {self.size_divisible}")
        if len(self.rpn.anchor_sizes) != len(self.roi.featmap_names):
            raise ValueError("rpn.anchor_sizes needs one entry per feature level in roi.featmap_names")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> OfflineStageConfig:
        rpn = dict(d["rpn"])
        rpn["anchor_sizes"] = tuple(tuple(s) for s in rpn["anchor_sizes"])
        rpn["aspect_ratios"] = tuple(rpn["aspect_ratios"])
        roi = dict(d["roi"])
        roi["featmap_names"] = tuple(roi["featmap_names"])
        return cls(neck=NeckConfig(**d["neck"]), rpn=RPNConfig(**rpn), roi=RoIHeadConfig(**roi),
                   size_divisible=int(d["size_divisible"]), tuned_levels=tuple(d.get("tuned_levels", ())))


def padded_size(height: int, width: int, divisible: int) -> tuple[int, int]:
    """(H, W) rounded up to multiples of ``divisible``."""
    return (-(-height // divisible) * divisible, -(-width // divisible) * divisible)


class OfflineStage(nn.Module):
    """Neck + RPN + RoI head over trunk features.

    Args:
        classes: the pre-training instance names (the box predictor has len(classes) + 1 outputs).
    """

    def __init__(self, classes: list[str], config: OfflineStageConfig = OfflineStageConfig()) -> None:
        super().__init__()
        if not classes or len(set(classes)) != len(classes):
            raise ValueError("classes must be a non-empty list of distinct names")
        self.config = config
        self.classes = list(classes)
        names = config.roi.featmap_names
        self.neck = Neck({n: LEVELS[n][1] for n in names}, config.neck)
        # Eval mode keeps the training count (500); "test" mode takes the best 300 of them (see build_rpn).
        testing_top_n = max(config.rpn.post_nms_top_n_train, config.rpn.post_nms_top_n_test)
        self.rpn = build_rpn(config.rpn, self.neck.out_channels, testing_top_n=testing_top_n)
        self.roi_heads = build_roi_heads(config.roi, self.neck.out_channels, len(classes) + 1)
        # the tuned blocks start from the ImageNet weights (a loaded file then overwrites them)
        self.trunk_tail = (TrunkTail(EfficientNetLite0Backbone(self.frozen_levels), config.tuned_levels)
                           if config.tuned_levels else None)

    @property
    def feature_dim(self) -> int:
        return self.config.roi.representation_size

    @property
    def frozen_levels(self) -> tuple[str, ...]:
        """The trunk levels the frozen ImageNet trunk gives the stage (the RoI head's, less the tuned ones and
        plus the level the tuned blocks start from)."""
        if not self.config.tuned_levels:
            return tuple(self.config.roi.featmap_names)
        tail_input = TrunkTail.input_level_of(self.config.tuned_levels)
        names = [n for n in self.config.roi.featmap_names if n not in self.config.tuned_levels]
        return tuple(sorted({*names, tail_input}, key=lambda n: LEVELS[n][2]))

    def complete_trunk(self, trunk: OrderedDict[str, Tensor],
                       tail: TrunkTail | None = None) -> OrderedDict[str, Tensor]:
        """``trunk`` with the tuned levels computed by the stage's tail (or ``tail``, e.g. a fused copy of it);
        unchanged when no level is tuned."""
        if self.trunk_tail is None:
            return trunk
        return (tail if tail is not None else self.trunk_tail).complete(trunk)

    def _image_list(self, trunk: OrderedDict[str, Tensor], image_sizes: list[tuple[int, int]]) -> ImageList:
        first = self.config.roi.featmap_names[0]
        fmap = trunk[first]
        stride = LEVELS[first][2]
        # The anchor generator reads only the padded shape (strides = padded size // grid size), so a
        # broadcast view stands in for the image batch without allocating it.
        shape = (fmap.shape[0], 3, fmap.shape[-2] * stride, fmap.shape[-1] * stride)
        return ImageList(torch.zeros((), dtype=fmap.dtype, device=fmap.device).expand(shape), list(image_sizes))

    def _check(self, trunk: OrderedDict[str, Tensor], image_sizes: list[tuple[int, int]]) -> None:
        missing = [n for n in self.frozen_levels if n not in trunk]
        if missing:
            raise ValueError(f"trunk features are missing levels {missing}")
        batch = trunk[self.frozen_levels[0]].shape[0]
        if len(image_sizes) != batch:
            raise ValueError(f"got {len(image_sizes)} image sizes for a batch of {batch} feature maps")

    def forward(self, trunk: OrderedDict[str, Tensor], image_sizes: list[tuple[int, int]],
                targets: list[dict[str, Tensor]]) -> dict[str, Tensor]:
        """Training losses.

        Args:
            trunk: frozen trunk features {level: Tensor[B, C, h, w]}, at least :attr:`frozen_levels` (tuned
                levels given are recomputed by the stage's tail).
            image_sizes: B true (H, W) sizes in pixels (before padding).
            targets: B dicts with "boxes" Tensor[G, 4] float xyxy pixels and "labels" Tensor[G] int64 in
                1..len(classes) (G may be 0).
        Returns:
            {"loss_objectness", "loss_rpn_box_reg", "loss_classifier", "loss_box_reg"} scalars.
        """
        self._check(trunk, image_sizes)
        trunk = self.complete_trunk(trunk)
        images = self._image_list(trunk, image_sizes)
        feats = self.neck(trunk)
        proposals, rpn_losses = self.rpn(images, feats, targets)
        _, head_losses = self.roi_heads(feats, proposals, images.image_sizes, targets)
        return {**rpn_losses, **head_losses}

    def propose(self, trunk: OrderedDict[str, Tensor], image_sizes: list[tuple[int, int]],
                tail: TrunkTail | None = None) -> tuple[OrderedDict[str, Tensor], list[Tensor]]:
        """Neck features and proposals (eval; call under no_grad) from the frozen trunk's features (as
        :meth:`forward`); ``tail``: a copy of the stage's tuned blocks to run instead (e.g. fused).

        Returns:
            (neck features {level: Tensor[B, C, h, w]}, B proposal Tensors [R, 4] xyxy pixels, R <= 500,
            sorted by decreasing objectness, clipped to each image).
        """
        self._check(trunk, image_sizes)
        trunk = self.complete_trunk(trunk, tail)
        images = self._image_list(trunk, image_sizes)
        feats = self.neck(trunk)
        proposals, _ = self.rpn(images, feats)
        return feats, proposals

    def roi_features(self, feats: OrderedDict[str, Tensor], proposals: list[Tensor],
                     image_sizes: list[tuple[int, int]], head: nn.Module | None = None) -> list[Tensor]:
        """fc7 features per image: list of Tensor[R_i, feature_dim] for proposals[i] Tensor[R_i, 4].

        ``head``: a copy of ``roi_heads.box_head`` to run instead (cast to bfloat16: the pooled RoIs are cast
        to its dtype, and the features come out in it; or quantised to int8: float32 in and out).
        """
        counts = [len(p) for p in proposals]
        if sum(counts) == 0:
            return [torch.zeros((0, self.feature_dim)) for _ in proposals]
        pooled = self.roi_heads.box_roi_pool(feats, proposals, image_sizes)  # [sum R, C, 7, 7] float32
        head = self.roi_heads.box_head if head is None else head
        pooled = pooled.to(head_input_dtype(head))
        return list(head(pooled).split(counts))  # [sum R, D] -> per image
