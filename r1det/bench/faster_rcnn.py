"""A torchvision FasterRCNN assembled from the off-line stage's pieces, for the fine-tuning baseline.

Same EfficientNet-Lite0 trunk (with the blocks the stage tuned, if any), same neck / RPN / RoI head (initialised
from an OfflineStage, e.g. the shipped weights), a new box predictor over the caller's classes. Images go in as
torchvision expects (float [3, H, W] in 0..1); the transform keeps 320x240 frames at their size and applies the
trunk's (x - 127) / 128 normalisation.
"""

from __future__ import annotations

import copy
from collections import OrderedDict

from torch import Tensor, nn
from torchvision.models.detection import FasterRCNN
from torchvision.models.detection.faster_rcnn import FastRCNNPredictor

from r1det.detection.offline.backbone import IMAGE_MEAN, IMAGE_STD, EfficientNetLite0Backbone
from r1det.detection.offline.stage import OfflineStage


class TrunkWithNeck(nn.Module):
    """Frozen trunk + trainable neck: ``[B, 3, H, W] -> {level: [B, out_channels, h, w]}``."""

    def __init__(self, trunk: EfficientNetLite0Backbone, neck: nn.Module) -> None:
        super().__init__()
        self.trunk = trunk
        self.neck = neck
        self.out_channels = neck.out_channels

    def forward(self, x: Tensor) -> OrderedDict[str, Tensor]:
        return self.neck(self.trunk(x))


def build_faster_rcnn(stage: OfflineStage, num_classes: int, trunk: EfficientNetLite0Backbone | None = None,
                      min_size: int = 240, max_size: int = 320) -> FasterRCNN:
    """FasterRCNN with copies of ``stage``'s neck, RPN and box head (and trunk blocks, loaded into ``trunk``)
    and a new predictor.

    Args:
        num_classes: including background.
        min_size / max_size: torchvision's resize bounds (pixels); the defaults keep 320x240 frames as they are.
    """
    if num_classes < 2:
        raise ValueError(f"num_classes must count background plus at least one class, got {num_classes}")
    cfg = stage.config
    trunk = trunk if trunk is not None else EfficientNetLite0Backbone(cfg.roi.featmap_names)
    if stage.trunk_tail is not None:  # the blocks the stage tuned replace the ImageNet ones
        trunk.load_blocks(stage.trunk_tail.backbone_state())
    rpn = copy.deepcopy(stage.rpn)
    roi = copy.deepcopy(stage.roi_heads)
    model = FasterRCNN(
        TrunkWithNeck(trunk, copy.deepcopy(stage.neck)),
        min_size=min_size, max_size=max_size,
        image_mean=[IMAGE_MEAN / 255.0] * 3, image_std=[IMAGE_STD / 255.0] * 3,
        rpn_anchor_generator=rpn.anchor_generator, rpn_head=rpn.head,
        rpn_pre_nms_top_n_train=cfg.rpn.pre_nms_top_n, rpn_pre_nms_top_n_test=cfg.rpn.pre_nms_top_n,
        rpn_post_nms_top_n_train=cfg.rpn.post_nms_top_n_train, rpn_post_nms_top_n_test=cfg.rpn.post_nms_top_n_test,
        rpn_nms_thresh=cfg.rpn.nms_thresh, rpn_fg_iou_thresh=cfg.rpn.fg_iou_thresh,
        rpn_bg_iou_thresh=cfg.rpn.bg_iou_thresh, rpn_batch_size_per_image=cfg.rpn.batch_size_per_image,
        rpn_positive_fraction=cfg.rpn.positive_fraction,
        box_roi_pool=roi.box_roi_pool, box_head=roi.box_head,
        box_predictor=FastRCNNPredictor(cfg.roi.representation_size, num_classes),
        box_score_thresh=cfg.roi.score_thresh, box_nms_thresh=cfg.roi.nms_thresh,
        box_detections_per_img=cfg.roi.detections_per_img, box_fg_iou_thresh=cfg.roi.fg_iou_thresh,
        box_bg_iou_thresh=cfg.roi.bg_iou_thresh, box_batch_size_per_image=cfg.roi.batch_size_per_image,
        box_positive_fraction=cfg.roi.positive_fraction,
    )
    model.transform.size_divisible = cfg.size_divisible
    return model
