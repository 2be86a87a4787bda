"""RoI feature head of the off-line stage: MultiScaleRoIAlign + TwoMLPHead (+ a box predictor over the
pre-training instances, used only to train the head), all from torchvision."""

from __future__ import annotations

from dataclasses import dataclass

from torchvision.models.detection.faster_rcnn import FastRCNNPredictor, TwoMLPHead
from torchvision.models.detection.roi_heads import RoIHeads
from torchvision.ops import MultiScaleRoIAlign


@dataclass(frozen=True)
class RoIHeadConfig:
    """RoI head settings.

    canonical_scale: a box of this side (pixels) is pooled from the stride-16 level (FPN's k0 = 4);
        112 instead of FPN's 224 because our frames are 320x240, not 800 px, so a 112 px box maps
        exactly onto a 7x7 window at stride 16.
    batch_size_per_image: RoIs sampled per image to train the head (128 rather than 512 to fit 2 CPU cores).
    """

    featmap_names: tuple[str, ...] = ("s8", "s16", "s32")
    output_size: int = 7
    sampling_ratio: int = 2
    canonical_scale: int = 112
    representation_size: int = 1024
    fg_iou_thresh: float = 0.5
    bg_iou_thresh: float = 0.5
    batch_size_per_image: int = 128
    positive_fraction: float = 0.25
    score_thresh: float = 0.05
    nms_thresh: float = 0.5
    detections_per_img: int = 100

    def __post_init__(self) -> None:
        if not self.featmap_names:
            raise ValueError("featmap_names must name at least one level")
        if self.output_size <= 0 or self.representation_size <= 0 or self.batch_size_per_image <= 0:
            raise ValueError("output_size, representation_size and batch_size_per_image must be positive")
        if self.canonical_scale <= 0:
            raise ValueError(f"canonical_scale must be positive, got {self.canonical_scale}")


def build_roi_pool(config: RoIHeadConfig) -> MultiScaleRoIAlign:
    """RoIAlign to ``[R, C, output_size, output_size]``, level chosen by box size (FPN rule)."""
    return MultiScaleRoIAlign(list(config.featmap_names), config.output_size, config.sampling_ratio,
                              canonical_scale=config.canonical_scale, canonical_level=4)


def build_box_head(config: RoIHeadConfig, in_channels: int) -> TwoMLPHead:
    """fc6 + fc7 (ReLU each): ``[R, C, s, s] -> [R, representation_size]``; the on-line stage's features."""
    return TwoMLPHead(in_channels * config.output_size ** 2, config.representation_size)


def build_roi_heads(config: RoIHeadConfig, in_channels: int, num_classes: int) -> RoIHeads:
    """Fast R-CNN head; ``num_classes`` counts the background (index 0)."""
    if num_classes < 2:
        raise ValueError(f"num_classes must count background plus at least one class, got {num_classes}")
    return RoIHeads(
        build_roi_pool(config),
        build_box_head(config, in_channels),
        FastRCNNPredictor(config.representation_size, num_classes),
        fg_iou_thresh=config.fg_iou_thresh,
        bg_iou_thresh=config.bg_iou_thresh,
        batch_size_per_image=config.batch_size_per_image,
        positive_fraction=config.positive_fraction,
        bbox_reg_weights=None,
        score_thresh=config.score_thresh,
        nms_thresh=config.nms_thresh,
        detections_per_img=config.detections_per_img,
    )
