"""Region Proposal Network of the off-line stage: torchvision's AnchorGenerator, RPNHead and
RegionProposalNetwork, configured with the authors' RoI numbers."""

from __future__ import annotations

from dataclasses import dataclass

from torchvision.models.detection.anchor_utils import AnchorGenerator
from torchvision.models.detection.rpn import RegionProposalNetwork, RPNHead


@dataclass(frozen=True)
class RPNConfig:
    """RPN settings.

    anchor_sizes: per feature level (s8, s16, s32), anchor sides in input pixels; every level must have the
        same number of sizes because one RPNHead is shared by all levels. Chosen for 320x240 frames, where
        objects span about 8-130 px (table-top median 53, hand-held median 70-80).
    pre_nms_top_n: per level (torchvision selects the top-n of each level separately). The authors' 6000
        is for one conv5 level; here 2000 per level (s8: 2000 of 7680 anchors at 320x240, s16: all 1920,
        s32: all 480, so at most 4400 in all) because CPU NMS cost grows with the square of the boxes:
        6000 per level made the RPN ~0.14 s per image, most of it NMS.
    post_nms_top_n_train / _test: proposals kept after NMS (500 to train, 300 to test).
    """

    anchor_sizes: tuple[tuple[int, ...], ...] = ((12, 24), (40, 80), (128, 256))
    aspect_ratios: tuple[float, ...] = (0.5, 1.0, 2.0)
    pre_nms_top_n: int = 2000
    post_nms_top_n_train: int = 500
    post_nms_top_n_test: int = 300
    nms_thresh: float = 0.7
    fg_iou_thresh: float = 0.7
    bg_iou_thresh: float = 0.3
    batch_size_per_image: int = 256
    positive_fraction: float = 0.5

    def __post_init__(self) -> None:
        if not self.anchor_sizes or len({len(s) for s in self.anchor_sizes}) != 1:
            raise ValueError(f"anchor_sizes must give the same number of sizes per level, got {self.anchor_sizes}")
        if any(s <= 0 for level in self.anchor_sizes for s in level) or any(r <= 0 for r in self.aspect_ratios):
            raise ValueError("anchor sizes and aspect ratios must be positive")
        if min(self.pre_nms_top_n, self.post_nms_top_n_train, self.post_nms_top_n_test) <= 0:
            raise ValueError("pre/post NMS top-n must be positive")
        if not 0.0 < self.nms_thresh <= 1.0:
            raise ValueError(f"nms_thresh must be in (0, 1], got {self.nms_thresh}")
        if not 0.0 <= self.bg_iou_thresh <= self.fg_iou_thresh <= 1.0:
            raise ValueError("expected 0 <= bg_iou_thresh <= fg_iou_thresh <= 1")

    @property
    def num_anchors_per_location(self) -> int:
        return len(self.anchor_sizes[0]) * len(self.aspect_ratios)


def build_anchor_generator(config: RPNConfig) -> AnchorGenerator:
    """One AnchorGenerator level per entry of ``config.anchor_sizes``."""
    return AnchorGenerator(sizes=config.anchor_sizes, aspect_ratios=(config.aspect_ratios,) * len(config.anchor_sizes))


def build_rpn(config: RPNConfig, in_channels: int, testing_top_n: int | None = None) -> RegionProposalNetwork:
    """Build the RPN.

    Args:
        in_channels: channels of every feature level.
        testing_top_n: proposals kept in eval mode; defaults to ``config.post_nms_top_n_test``. The
            feature extractor passes ``post_nms_top_n_train`` and slices the first 300 (proposals come out
            sorted by objectness) so that one model serves both its "train" and "test" modes.
    """
    head = RPNHead(in_channels, config.num_anchors_per_location)
    return RegionProposalNetwork(
        build_anchor_generator(config),
        head,
        fg_iou_thresh=config.fg_iou_thresh,
        bg_iou_thresh=config.bg_iou_thresh,
        batch_size_per_image=config.batch_size_per_image,
        positive_fraction=config.positive_fraction,
        pre_nms_top_n={"training": config.pre_nms_top_n, "testing": config.pre_nms_top_n},
        post_nms_top_n={"training": config.post_nms_top_n_train,
                        "testing": testing_top_n if testing_top_n is not None else config.post_nms_top_n_test},
        nms_thresh=config.nms_thresh,
    )
