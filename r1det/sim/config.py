"""Simulator configuration."""
from __future__ import annotations

from dataclasses import dataclass

from r1det.robot import CAMERA_HFOV_DEG

from .shift import SHIFT_FACTORS, check_factors


@dataclass(frozen=True)
class SimConfig:
    """Settings of :class:`r1det.sim.Simulator`.

    Attributes:
        width, height: image size of every camera in pixels (320x240 default, 640x480 selectable; any
            size from 16x16 up to 1280x960 works, the field of view stays ``hfov_deg`` horizontally).
        seed: seed of scene randomness (the person's look, motion phases, table jitter) when a scene call
            passes none of its own.
        catalog_seed: seed of the object catalog (shapes, colours, textures, splits).
        rate_hz: frames per second; ``step()`` advances the simulation by ``1 / rate_hz`` seconds.
        min_visible_px: objects with fewer visible pixels get no ground-truth box.
        hfov_deg: horizontal field of view of both cameras in degrees.
        near_m, far_m: depth clipping planes in metres.
        shadows: render shadows (about 10x slower on a software renderer; off by default).
        msaa_samples: multisample anti-aliasing samples (0 = off, the fast default).
        table_shift: the table top's domain-shift factors that are on (:data:`r1det.sim.shift.SHIFT_FACTORS`,
            all by default; ``()`` gives the plain table of earlier releases). Hand-held scenes ignore it.
    """

    width: int = 320
    height: int = 240
    seed: int = 0
    catalog_seed: int = 0
    rate_hz: float = 30.0
    min_visible_px: int = 30
    hfov_deg: float = CAMERA_HFOV_DEG
    near_m: float = 0.03
    far_m: float = 12.0
    shadows: bool = False
    msaa_samples: int = 0
    table_shift: tuple[str, ...] = SHIFT_FACTORS

    def __post_init__(self) -> None:
        if not (16 <= self.width <= 1280 and 16 <= self.height <= 960):
            raise ValueError(
                f"image size must be within 16x16..1280x960 pixels, got {self.width}x{self.height}"
            )
        if not 1.0 <= self.rate_hz <= 500.0:
            raise ValueError(f"rate_hz must be within 1..500 frames per second, got {self.rate_hz}")
        if self.min_visible_px < 1:
            raise ValueError(f"min_visible_px must be >= 1 pixel, got {self.min_visible_px}")
        if not 10.0 <= self.hfov_deg <= 120.0:
            raise ValueError(f"hfov_deg must be within 10..120 degrees, got {self.hfov_deg}")
        if not 0.0 < self.near_m < self.far_m:
            raise ValueError(f"need 0 < near_m < far_m metres, got near {self.near_m}, far {self.far_m}")
        check_factors(self.table_shift)
        if self.msaa_samples not in (0, 2, 4, 8):
            raise ValueError(f"msaa_samples must be one of 0, 2, 4, 8, got {self.msaa_samples}")
