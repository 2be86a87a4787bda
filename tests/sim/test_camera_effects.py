"""The camera factor's effects on an image, without the simulator."""
from __future__ import annotations

import numpy as np
import pytest

from r1det.sim.camera_effects import CameraEffects, CameraEffectsConfig, blur_kernel


def test_blur_kernel_is_a_normalised_line_of_the_sweep():
    assert blur_kernel(0.6, 0.5) is None  # under a pixel: no blur
    k = blur_kernel(9.0, 0.0)
    assert k is not None and k.sum() == pytest.approx(1.0, abs=1e-5)
    cols = np.flatnonzero(k.sum(0) > 0.01)
    rows = np.flatnonzero(k.sum(1) > 0.01)
    assert 8 <= cols.size <= 11 and rows.size <= 2  # horizontal, about 9 px long
    diag = blur_kernel(6.0, 6.0)
    assert diag is not None and np.allclose(diag, diag.T, atol=1e-6)  # 45 degrees


def test_noise_has_the_shot_and_read_spread():
    grey = 128
    rgb = np.full((120, 160, 3), grey, np.uint8)
    cfg = CameraEffectsConfig(ae_target=float((grey / 255) ** 2.2))  # the exposure keeps this image as it is
    out = CameraEffects(cfg).apply(rgb, (0.0, 0.0), 0.0, np.random.default_rng(1))
    assert out.mean() == pytest.approx(grey, abs=1.0)
    assert out.std() == pytest.approx(np.sqrt(cfg.read_noise ** 2 + cfg.shot_noise * grey), rel=0.1)
    again = CameraEffects(cfg).apply(rgb, (0.0, 0.0), 0.0, np.random.default_rng(1))
    assert np.array_equal(out, again)


def test_exposure_lags_behind_a_change_of_brightness():
    cfg = CameraEffectsConfig(ae_drift=0.0, read_noise=0.0, shot_noise=0.0)
    fx = CameraEffects(cfg)
    rng = np.random.default_rng(0)
    dark, bright = np.full((60, 80, 3), 40, np.uint8), np.full((60, 80, 3), 160, np.uint8)
    settled_dark = fx.apply(dark, (0, 0), 0.0, rng).mean()
    assert settled_dark > 40  # a dark view is brightened
    t, means = 0.0, []
    for _ in range(90):  # 3 s at 30 frames/s
        t += 1 / 30
        means.append(fx.apply(bright, (0, 0), t, rng).mean())
    target = CameraEffects(cfg).apply(bright, (0, 0), 0.0, rng).mean()  # what a settled camera gives
    assert means[0] > target + 20  # too bright at first: the gain of the dark view
    assert abs(means[-1] - target) < 2  # then it settles
    assert all(a >= b - 1e-6 for a, b in zip(means, means[1:]))  # monotonically, without overshoot
    fx.reset()
    assert fx.apply(bright, (0, 0), 10.0, rng).mean() == pytest.approx(target, abs=1)


def test_a_sweep_blurs_along_its_direction_only():
    img = np.zeros((64, 64, 3), np.uint8)
    img[:, 32] = 255  # a vertical line
    img[32, :] = 255  # a horizontal line
    cfg = CameraEffectsConfig(ae_gain=(1.0, 1.0), ae_drift=0.0, read_noise=0.0, shot_noise=0.0)
    out = CameraEffects(cfg).apply(img, (8.0, 0.0), 0.0, np.random.default_rng(0)).mean(2)
    assert out[10, 28] > 0 and out[10, 36] > 0 and out[10, 26] == 0  # the vertical line spreads 4 px each way
    assert out[10, 32] < 100  # and loses its peak
    assert out[36, 10] == 0 and out[28, 10] == 0 and out[32, 10] == 255  # the horizontal one stays sharp
