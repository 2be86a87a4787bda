"""Trainable top-down neck over the frozen trunk: torchvision's FeaturePyramidNetwork.

The frozen EfficientNet-Lite0 levels have different widths (40, 112, 320 channels); the RPN head and
MultiScaleRoIAlign need one width, so a small FPN maps them all to ``out_channels`` and lets the deep,
semantic stride-32 features flow down to the stride-8 map that small table-top objects need.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

from torch import Tensor, nn
from torchvision.ops import FeaturePyramidNetwork


@dataclass(frozen=True)
class NeckConfig:
    """out_channels: width of every output level (the RoI features have out_channels * 7 * 7 inputs)."""

    out_channels: int = 128

    def __post_init__(self) -> None:
        if self.out_channels <= 0:
            raise ValueError(f"out_channels must be positive, got {self.out_channels}")


class Neck(nn.Module):
    """FPN over the trunk levels.

    ``forward(features)`` maps ``{"s8": [B, 40, h8, w8], "s16": [B, 112, h16, w16], "s32": [B, 320, h32, w32]}``
    to the same keys with ``out_channels`` channels each (same spatial sizes).
    """

    def __init__(self, in_channels: dict[str, int], config: NeckConfig = NeckConfig()) -> None:
        super().__init__()
        if not in_channels:
            raise ValueError("in_channels must name at least one level")
        self.config = config
        self.names = tuple(in_channels)
        self.out_channels = config.out_channels
        self.fpn = FeaturePyramidNetwork([in_channels[n] for n in self.names], config.out_channels)

    def forward(self, features: OrderedDict[str, Tensor]) -> OrderedDict[str, Tensor]:
        missing = [n for n in self.names if n not in features]
        if missing:
            raise ValueError(f"features is missing levels {missing}; expected {self.names}")
        return self.fpn(OrderedDict((n, features[n]) for n in self.names))
