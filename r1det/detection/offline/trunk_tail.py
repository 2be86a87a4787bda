"""The trunk's deepest blocks, trained with the off-line stage (``OfflineStageConfig.tuned_levels``).

Fine-tuning the last stages of an ImageNet backbone is what torchvision's detection recipes do by default
(``trainable_backbone_layers=3``) and what the fine-tuning baseline of ``r1det bench detector`` does. Here the
blocks that produce the tuned levels are copied out of the frozen trunk and trained beside the neck, RPN and RoI
head, on the cached output of the level before them (pre-training caches the frozen part once, as before). The
on-line stage then runs the same blocks, so a tuned trunk costs nothing at inference: the blocks are the trunk's
own, only their weights differ.
"""

from __future__ import annotations

import copy
from collections import OrderedDict

import torch
from torch import Tensor, nn

from r1det.detection.offline.backbone import LEVELS, EfficientNetLite0Backbone, fuse_for_inference

TUNABLE = (("s32",), ("s16", "s32"))
"""The level sets a tail can produce: the deepest one, or the two deepest (the first level needs the stem)."""


class TrunkTail(nn.Module):
    """EfficientNet-Lite0 blocks from the one after ``input_level`` to the deepest tuned level.

    ``forward(x)`` with x Tensor[B, C_in, h, w], the trunk's ``input_level`` output, returns
    ``{level: Tensor[B, C, h', w']}`` for each tuned level (shapes as :class:`EfficientNetLite0Backbone`).
    BatchNorm always runs in eval mode (ImageNet statistics; its affine parameters train with the rest), as the
    fine-tuning baseline keeps it.

    Args:
        backbone: the trunk whose blocks are copied (deep copies: the backbone is not changed).
        levels: one of :data:`TUNABLE`.
    """

    def __init__(self, backbone: EfficientNetLite0Backbone, levels: tuple[str, ...]) -> None:
        super().__init__()
        if tuple(levels) not in TUNABLE:
            raise ValueError(f"tuned trunk levels must be one of {TUNABLE}, got {tuple(levels)}")
        self.levels = tuple(levels)
        self.input_level = self.input_level_of(self.levels)
        self.first_block = LEVELS[self.input_level][0] + 1
        last = LEVELS[levels[-1]][0]
        self.blocks = nn.ModuleList(copy.deepcopy(b) for b in backbone.net._blocks[self.first_block:last + 1])
        self._outputs = {LEVELS[lv][0]: lv for lv in levels}
        for p in self.parameters():
            p.requires_grad_(True)
        self.eval()

    @staticmethod
    def input_level_of(levels: tuple[str, ...]) -> str:
        """The trunk level the blocks of ``levels`` start from (the one before the first of them)."""
        order = sorted(LEVELS, key=lambda lv: LEVELS[lv][2])
        return order[order.index(levels[0]) - 1]

    def train(self, mode: bool = True) -> TrunkTail:
        """BatchNorm keeps the ImageNet statistics: the tail stays in eval mode whatever ``mode`` is."""
        return super().train(False)

    def forward(self, x: Tensor) -> OrderedDict[str, Tensor]:
        out: OrderedDict[str, Tensor] = OrderedDict()
        for idx, block in enumerate(self.blocks, start=self.first_block):
            x = block(x)
            if idx in self._outputs:
                out[self._outputs[idx]] = x
        return out

    def complete(self, trunk: OrderedDict[str, Tensor]) -> OrderedDict[str, Tensor]:
        """The trunk's levels with the tuned ones computed by this tail from ``trunk[input_level]`` (tuned levels
        given in ``trunk``, e.g. a cache of the ImageNet trunk, are replaced)."""
        if self.input_level not in trunk:
            raise ValueError(f"the tuned trunk needs the {self.input_level!r} level, got {list(trunk)}")
        done = OrderedDict((k, v) for k, v in trunk.items() if k not in self.levels)
        done.update(self(trunk[self.input_level]))
        return done

    def backbone_state(self) -> dict[str, Tensor]:
        """The tail's weights under the names of ``EfficientNetLite0Backbone.net``'s state dict."""
        return {f"_blocks.{self.first_block + j}.{k}": v for j, block in enumerate(self.blocks)
                for k, v in block.state_dict().items()}

    @torch.no_grad()
    def fused(self) -> TrunkTail:
        """A frozen copy for inference, BatchNorm folded (as ``EfficientNetLite0Backbone.fused_for_inference``);
        feed it channels_last input."""
        out = copy.deepcopy(self)
        fuse_for_inference(list(out.blocks))
        for p in out.parameters():
            p.requires_grad_(False)
        return out.to(memory_format=torch.channels_last).eval()
