"""The camera factor of the table shift: what a real head camera adds to a render while the robot explores.

Three effects, in the order light meets them:

1. **Motion blur.** While the shutter is open (:data:`EXPOSURE_S`) a turning head sweeps the image: a point
   near the image centre moves ``(fx * w_y, fy * w_x) * exposure`` pixels for the camera's angular velocity
   ``w`` (rad/s, camera frame; MuJoCo's ``mj_objectVelocity``). The render is convolved with a line of that
   length and direction (translation of the camera and roll are small beside it and left out).
2. **Auto-exposure.** The camera's gain follows the scene's brightness with a lag (time constant
   :attr:`CameraEffectsConfig.ae_time_s`) and a metering error that drifts slowly, so a view that turns
   from a bright table to a dark corner is first too dark, then recovers, and the same view is a little
   brighter or darker from one moment to the next. The gain works on linear light (sRGB gamma 2.2).
   There is no auto white balance: a warm or cool room keeps its colour cast, as with a fixed white balance.
3. **Sensor noise.** Shot noise (variance proportional to the signal) plus read noise, per pixel and
   channel. Drawing 230 000 normal numbers a frame took 4 ms of CPU here, more than half the render, so
   each camera draws a bank of :data:`NOISE_BANK` noise images once (seeded) and a frame takes a window of
   one of them at an offset drawn from the frame's random stream (keyed by the frame's seq): reproducible,
   and two frames share their noise only if they draw the same image and offset (1 in 4356).

The effects change only the colour image: depth and ground truth stay those of the render.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

#: Shutter time in seconds (half the frame period of a 30 frames/s camera).
EXPOSURE_S = 1.0 / 60.0
_GAMMA = 2.2
#: Noise images drawn once per camera, and the margin (pixels) a frame's window may move within one.
NOISE_BANK = 4
NOISE_MARGIN = 32
#: Linear light of each 8-bit sRGB level (gamma 2.2).
_LINEAR = ((np.arange(256) / 255.0) ** _GAMMA).astype(np.float32)


@dataclass(frozen=True)
class CameraEffectsConfig:
    """Settings of :class:`CameraEffects`.

    Attributes:
        exposure_s: shutter time (seconds) for the motion blur.
        ae_target: the mean linear brightness (0-1) the auto-exposure aims at.
        ae_time_s: time constant (seconds) with which the gain follows the scene.
        ae_gain: (lowest, highest) gain.
        ae_drift: spread (log gain) of the metering error's random walk per second; ae_drift_max: its bound.
        read_noise: standard deviation of the read noise (8-bit levels). shot_noise: variance per level of
            signal (8-bit levels), so a mid-grey pixel (128) has sqrt(read^2 + shot * 128) levels of noise.
    """

    exposure_s: float = EXPOSURE_S
    ae_target: float = 0.20
    ae_time_s: float = 0.6
    ae_gain: tuple[float, float] = (0.5, 2.5)
    ae_drift: float = 0.05
    ae_drift_max: float = 0.12
    read_noise: float = 1.2
    shot_noise: float = 0.06


def blur_kernel(du: float, dv: float) -> np.ndarray | None:
    """Normalised line kernel float32 [k, k] for a sweep of ``(du, dv)`` pixels; None below one pixel."""
    length = float(np.hypot(du, dv))
    if length < 1.0:
        return None
    k = 2 * int(np.ceil(length / 2)) + 1
    kernel = np.zeros((k, k), np.float32)
    c = k // 2
    ux, uy = du / 2, dv / 2
    # drawn with sub-pixel precision (4 fractional bits), anti-aliased, so short sweeps keep their length
    shift = 4
    p0 = (int(round((c - ux) * 16)), int(round((c - uy) * 16)))
    p1 = (int(round((c + ux) * 16)), int(round((c + uy) * 16)))
    cv2.line(kernel, p0, p1, 1.0, 1, cv2.LINE_AA, shift)
    total = float(kernel.sum())
    return kernel / total if total > 0 else None


class CameraEffects:
    """Blur, auto-exposure and noise of one camera; one per camera, reset at each scene start.

    Args:
        config: the effects' settings.
    """

    def __init__(self, config: CameraEffectsConfig | None = None) -> None:
        self.config = config or CameraEffectsConfig()
        self.gain: float | None = None
        self.bias = 0.0
        self._last_t: float | None = None
        self._bank: np.ndarray | None = None  # float32 [NOISE_BANK, H + margin, W + margin, 3], N(0, 1)

    def _noise(self, shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
        """Standard normal noise float32 ``shape``: a window of the bank at an offset drawn from ``rng``."""
        h, w = shape[0], shape[1]
        m = NOISE_MARGIN
        if self._bank is None or self._bank.shape[1:3] != (h + m, w + m):
            bank_rng = np.random.default_rng(20_141)  # fixed: the frame's stream picks the window
            self._bank = bank_rng.standard_normal((NOISE_BANK, h + m, w + m, 3), dtype=np.float32)
        k, dy, dx = int(rng.integers(NOISE_BANK)), int(rng.integers(m + 1)), int(rng.integers(m + 1))
        return self._bank[k, dy:dy + h, dx:dx + w]

    def reset(self) -> None:
        """A new scene: the exposure settles afresh on the first frame."""
        self.gain, self.bias, self._last_t = None, 0.0, None

    def apply(self, rgb: np.ndarray, sweep_px: tuple[float, float], t: float,
              rng: np.random.Generator) -> np.ndarray:
        """The camera's image of the render ``rgb``.

        Args:
            rgb: uint8 [H, W, 3] render. sweep_px: (du, dv) image motion during the exposure, pixels.
            t: simulation time of the frame (seconds), for the exposure's lag and drift.
            rng: the frame's random stream (noise, drift).
        Returns:
            uint8 [H, W, 3].
        """
        cfg = self.config
        kernel = blur_kernel(*sweep_px)
        # asarray: no copy (both are uint8 already); it gives mypy the dtype that indexes the look-up tables
        img = np.asarray(cv2.filter2D(rgb, -1, kernel, borderType=cv2.BORDER_REFLECT) if kernel is not None
                         else rgb, np.uint8)
        mean = float(_LINEAR[img[::4, ::4]].mean())  # metering on every 16th pixel
        target = float(np.clip(cfg.ae_target / max(mean, 1e-4), *cfg.ae_gain))
        dt = 0.0 if self._last_t is None else max(0.0, t - self._last_t)
        self._last_t = t
        if dt > 0:
            step = rng.normal(0.0, cfg.ae_drift * np.sqrt(dt))
            self.bias = float(np.clip(self.bias + step, -cfg.ae_drift_max, cfg.ae_drift_max))
        if self.gain is None:
            self.gain = target
        else:
            self.gain += (target - self.gain) * (1.0 - np.exp(-dt / cfg.ae_time_s))
        gain = float(np.clip(self.gain * np.exp(self.bias), *cfg.ae_gain))
        # the exposure and the noise's spread are functions of the 8-bit level: two 256-entry tables
        level = (np.clip(_LINEAR * gain, 0.0, 1.0) ** (1.0 / _GAMMA) * 255.0).astype(np.float32)
        spread = np.sqrt(cfg.read_noise ** 2 + cfg.shot_noise * level).astype(np.float32)
        out = level[img]
        out += spread[img] * self._noise(img.shape, rng)
        out += 0.5
        np.clip(out, 0, 255, out=out)
        return out.astype(np.uint8)
