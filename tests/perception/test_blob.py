"""The closest depth blob (automatic in-hand ground truth): synthetic depth cases and real simulator frames."""
from __future__ import annotations

import numpy as np
import pytest

from r1det.boxes import pair_iou
from r1det.perception.blob import BlobConfig, closest_blob, plateau_cut

H, W = 240, 320


def scene(bg: float = 2.0, h: int = H, w: int = W) -> np.ndarray:
    return np.full((h, w), bg, np.float32)


# ----------------------------------------------------------------------------- synthetic depth
def test_nearest_blob_wins_over_a_farther_bigger_one():
    d = scene()
    d[20:120, 150:300] = 1.0  # big, far (still in the window)
    d[100:140, 40:80] = 0.5   # small, near
    b = closest_blob(d)
    assert b is not None
    assert b.box == (40.0, 100.0, 80.0, 140.0)
    assert b.area == 40 * 40
    assert b.depth == pytest.approx(0.5)


@pytest.mark.parametrize("fill", [2.0, 0.0, np.nan, np.inf, 0.1])
def test_nothing_in_the_depth_window_gives_none(fill):
    assert closest_blob(scene(fill)) is None


def test_no_readings_and_nan_are_ignored():
    d = scene(np.nan)
    d[::7, ::5] = 0.0
    d[50:90, 60:100] = 0.6
    d[60, 70] = np.nan        # holes inside the object
    d[70, 80] = 0.0
    d[10, 10] = -np.inf
    d[200, 300] = np.inf
    b = closest_blob(d)
    assert b is not None and b.box == (60.0, 50.0, 100.0, 90.0)
    assert b.depth == pytest.approx(0.6)


def test_area_limits_scale_with_resolution():
    cfg = BlobConfig(min_area=300, max_area=2000)
    small = scene()
    small[100:120, 100:120] = 0.5  # 400 px
    assert closest_blob(small, cfg) is not None
    big = scene(h=2 * H, w=2 * W)
    big[200:220, 200:220] = 0.5    # 400 px at 640x480 = 100 px at 320x240: too small
    assert closest_blob(big, cfg) is None
    big[200:240, 200:240] = 0.5    # 1600 px at 640x480 = 400 px at 320x240
    b = closest_blob(big, cfg)
    assert b is not None and b.area == 1600
    huge = scene()
    huge[50:150, 50:150] = 0.5     # 10000 px > max_area
    assert closest_blob(huge, cfg) is None
    assert closest_blob(huge, BlobConfig()) is not None  # the default cap takes a near book (≈ 19000 px)


@pytest.mark.parametrize("shape", [(H, W, 1), (H * W,), (0, 5), (H, 0)])
def test_bad_shape_raises(shape):
    with pytest.raises(ValueError, match="depth must be"):
        closest_blob(np.zeros(shape, np.float32))


def test_receding_arm_behind_the_object_is_cut_off():
    """An object in front of a hand/forearm that recedes continuously into the teacher's body."""
    d = scene()
    d[60:200, 0:320] = 0.85                           # the teacher's torso
    d[100:140, 100:140] = 0.50                        # the held object, 40x40 px
    cols = np.arange(140, 260)
    d[110:130, 140:260] = (0.53 + (cols - 140) * 0.0027)[None, :]  # the arm, 0.53 -> 0.85 m
    b = closest_blob(d)
    assert b is not None
    assert b.box == (100.0, 100.0, 140.0, 140.0)
    assert 0.02 <= b.margin <= 0.04
    # the old fixed 0.12 m margin keeps ~45 px of arm: IoU with the object's box far below 0.7
    old = closest_blob(d, BlobConfig(min_margin=0.12, depth_margin=0.12))
    assert pair_iou(old.box, (100, 100, 140, 140)) < 0.6


def test_deep_object_is_not_cut_early():
    """A surface tilted away from the camera (0.50 -> 0.66 m, like a tilted book) is kept whole."""
    d = scene()
    rows = np.arange(40, 200)
    d[40:200, 100:200] = (0.50 + (rows - 40) * 0.001)[:, None]
    b = closest_blob(d)
    assert b is not None and b.box == (100.0, 40.0, 200.0, 200.0)


def test_plateau_cut_finds_the_first_gap():
    cfg = BlobConfig()
    obj = np.linspace(0.0, 0.04, 1000)                 # the object: 4 cm deep
    arm = np.linspace(0.07, 0.2, 1300)                 # hand and arm from 7 cm on
    assert 0.04 <= plateau_cut(np.concatenate([obj, arm]), cfg) <= 0.055
    assert plateau_cut(np.linspace(0, 0.2, 5000), cfg) == pytest.approx(cfg.depth_margin)  # no plateau
    assert plateau_cut(np.zeros(100), cfg) == pytest.approx(cfg.min_margin + cfg.plateau_window)  # flat


@pytest.mark.parametrize("bad", [dict(near=1.0, far=0.5), dict(min_area=0), dict(min_area=10, max_area=5),
                                 dict(depth_margin=0), dict(min_margin=0.3), dict(depth_step=0),
                                 dict(plateau_window=0), dict(plateau_growth=-1), dict(open_px=-1),
                                 dict(near_percentile=101)])
def test_config_validation(bad):
    with pytest.raises(ValueError):
        BlobConfig(**bad)


# ----------------------------------------------------------------------------- simulator frames
@pytest.fixture(scope="module")
def handheld_frames():
    """(name, motion, depth, gt box) for every test object and motion, 3 frames 0.67 s apart (315 frames)."""
    from r1det.sim import MOTIONS, SimConfig, Simulator

    out = []
    with Simulator(SimConfig(width=W, height=H)) as sim:
        for inst in sim.catalog.test:
            for motion in MOTIONS:
                sim.scene_handheld(inst.name, motion, seed=3)
                for k in range(3):
                    for _ in range(20 if k else 5):
                        sim.step()
                    cam = sim.render(("head",)).cameras["head"]
                    gt = [g.box for g in cam.gt if g.label == inst.name]
                    if gt:
                        out.append((inst.name, motion, cam.depth, gt[0]))
    return out


def _score(frames, cfg):
    ious = []
    for _, _, depth, gt in frames:
        b = closest_blob(depth, cfg)
        ious.append(pair_iou(b.box if b else None, gt))
    return np.asarray(ious)


def test_blob_matches_ground_truth_on_handheld_frames(handheld_frames):
    assert len(handheld_frames) >= 300
    ious = _score(handheld_frames, BlobConfig())
    frac = float((ious >= 0.7).mean())
    assert frac >= 0.9, f"IoU >= 0.7 on {frac:.3f} of {len(ious)} frames"
    assert float((ious > 0).mean()) >= 0.97
    # no object category fails most of its frames
    for cat in {n.split("_")[0] for n, *_ in handheld_frames}:
        sel = np.array([n.startswith(cat + "_") for n, *_ in handheld_frames])
        assert (ious[sel] >= 0.7).mean() >= 0.6, cat


def test_the_old_fixed_margin_fails_the_same_frames(handheld_frames):
    """The previous defaults (fixed 0.12 m margin, 5000 px cap, 3 px opening) miss the target: the score
    above measures something."""
    old = BlobConfig(depth_margin=0.12, min_margin=0.12, max_area=5000, open_px=3)
    assert float((_score(handheld_frames, old) >= 0.7).mean()) < 0.75
