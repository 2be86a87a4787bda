"""Pre-training: proposal recall, data and cache, the schedule and training loop, and `r1det pretrain` end to end."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from r1det.detection.offline.backbone import EfficientNetLite0Backbone
from r1det.detection.offline.extractor import FeatureExtractor
from r1det.detection.offline.stage import OfflineStage
from r1det.detection.offline.weights import load_stage
from r1det.detection.pretrain.config import PretrainConfig
from r1det.detection.pretrain.data import (
    SimSceneConfig,
    TrunkCache,
    build_cache,
    keep_valid_boxes,
    synthetic_class_names,
    synthetic_frames,
)
from r1det.detection.pretrain.loop import make_targets, train_stage
from r1det.detection.pretrain.recall import RecallResult, proposal_recall
from r1det.detection.pretrain.train import main

torch.set_num_threads(2)


@pytest.fixture(scope="module")
def backbone() -> EfficientNetLite0Backbone:
    return EfficientNetLite0Backbone()


# ---------------------------------------------------------------------------------------- recall
def test_proposal_recall_counts_gt_boxes_matched_at_the_threshold():
    gt = [torch.tensor([[0.0, 0, 10, 10], [20, 20, 40, 40]])]
    props = [torch.tensor([[0.0, 0, 10, 12], [100, 100, 110, 110], [20, 20, 30, 30]])]
    r = proposal_recall(props, gt, iou_threshold=0.5)
    assert (r.hits, r.total) == (1, 2) and r.recall == 0.5  # IoU 10/12 hits; 100/400 misses
    assert proposal_recall(props, gt, iou_threshold=0.2).hits == 2
    assert proposal_recall(props, gt, top_n=1).hits == 1 and proposal_recall(props, gt, top_n=2).hits == 1


def test_proposal_recall_empty_inputs():
    assert math.isnan(proposal_recall([], []).recall)
    none = proposal_recall([torch.zeros((0, 4))], [torch.tensor([[0.0, 0, 5, 5]])])
    assert (none.hits, none.total) == (0, 1)
    nogt = proposal_recall([torch.tensor([[0.0, 0, 5, 5]])], [torch.zeros((0, 4))])
    assert nogt.total == 0 and math.isnan(nogt.recall)
    assert (RecallResult(1, 2) + RecallResult(2, 2)).recall == 0.75
    with pytest.raises(ValueError, match="proposal sets"):
        proposal_recall([torch.zeros((0, 4))], [])
    with pytest.raises(ValueError, match=r"Tensor\[N, 4\]"):
        proposal_recall([torch.zeros((3,))], [torch.zeros((0, 4))])


# ------------------------------------------------------------------------------------------ data
def test_keep_valid_boxes_clips_and_drops_slivers():
    b, lab = keep_valid_boxes(np.array([[-5, -5, 10, 10], [0, 0, 1, 50], [300, 200, 400, 300]]), ["a", "b", "c"],
                              240, 320)
    assert lab == ["a", "c"] and b.tolist() == [[0, 0, 10, 10], [300, 200, 320, 240]]
    b, lab = keep_valid_boxes(np.zeros((0, 4)), [], 240, 320)
    assert b.shape == (0, 4) and lab == []


def test_synthetic_frames_boxes_bound_the_drawn_shapes():
    for f in synthetic_frames(5, seed=2, classes=synthetic_class_names()[:3]):
        assert f.image.shape == (240, 320, 3) and f.image.dtype == np.uint8
        assert set(f.labels) <= set(synthetic_class_names()[:3])
        assert ((f.boxes[:, 2:] - f.boxes[:, :2]) >= 2).all()
        assert (f.boxes[:, [0, 2]] <= 320).all() and (f.boxes[:, [1, 3]] <= 240).all()
    with pytest.raises(ValueError, match="unknown"):
        next(synthetic_frames(1, 0, classes=["dragon_0"]))


def test_cache_round_trip_and_matches_live_backbone(tmp_path, backbone):
    fr = list(synthetic_frames(3, seed=4))
    cache = build_cache(iter(fr), backbone, 32, batch_size=2)
    assert len(cache) == 3 and cache.levels["s8"].shape == (3, 40, 32, 40)  # 240 padded to 256
    cache.save(tmp_path / "c.pt")
    again = TrunkCache.load(tmp_path / "c.pt")
    assert again.labels == cache.labels and torch.equal(again.levels["s16"], cache.levels["s16"])
    torch.manual_seed(0)
    ex = FeatureExtractor(OfflineStage(synthetic_class_names()), _dummy_norm(), backbone)
    live = ex.extract([f.image for f in fr])
    trunk, sizes = cache.batch([0, 1, 2])
    from_cache = ex.extract_from_trunk(trunk, sizes)
    from torchvision.ops import box_iou

    for (pl, _), (pc, _) in zip(live, from_cache):  # float16 cache: same proposals up to rounding and ties
        assert len(pl) == len(pc)
        assert (box_iou(pl[:100], pc).max(dim=1).values > 0.95).float().mean() > 0.95
    with pytest.raises(ValueError, match="no frames"):
        build_cache(iter([]), backbone, 32)


def _dummy_norm():
    from r1det.detection.offline.feature_stats import PretrainNormalizer

    return PretrainNormalizer.from_stats(torch.zeros(1024), 1.0)


# -------------------------------------------------------------------------------------- training
def test_make_targets_refuses_labels_outside_the_pretraining_classes(backbone):
    cache = build_cache(synthetic_frames(2, seed=1, classes=["ellipse_0"]), backbone, 32)
    t = make_targets(cache, [0, 1], {"ellipse_0": 0})
    assert t[0]["labels"].dtype == torch.int64 and (t[0]["labels"] == 1).all()
    with pytest.raises(ValueError, match="not a pre-training class"):
        make_targets(cache, [0], {"rectangle_0": 0})


def test_training_lowers_the_loss(backbone):
    cache = build_cache(synthetic_frames(12, seed=3), backbone, 32)
    torch.manual_seed(0)
    stage = OfflineStage(synthetic_class_names())
    history = train_stage(stage, cache, PretrainConfig(data="synthetic", epochs=3, batch_size=4, warmup_iters=2,
                                                       lr=2e-3))
    assert [h["epoch"] for h in history] == [1, 2, 3]
    total = [sum(h[k] for k in ("loss_objectness", "loss_rpn_box_reg", "loss_classifier", "loss_box_reg"))
             for h in history]
    assert total[-1] < 0.8 * total[0], total
    assert not stage.training


def test_fixed_batch_budget_is_deterministic(backbone):
    cache = build_cache(synthetic_frames(12, seed=3), backbone, 32)
    config = PretrainConfig(data="synthetic", epochs=3, batch_size=4, warmup_iters=1, max_batches=5)
    weights = []
    for _ in range(2):
        torch.manual_seed(0)
        stage = OfflineStage(synthetic_class_names())
        history = train_stage(stage, cache, config)
        assert [h["batches"] for h in history] == [3, 2]  # 5 batches: one epoch of 3, then 2
        weights.append(stage.state_dict())
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])


def test_training_time_cap_stops_before_the_first_batch(backbone):
    cache = build_cache(synthetic_frames(4, seed=5), backbone, 32)
    stage = OfflineStage(synthetic_class_names())
    before = {k: v.clone() for k, v in stage.state_dict().items()}
    history = train_stage(stage, cache, PretrainConfig(data="synthetic", epochs=2, train_minutes=1e-9))
    assert history == []
    assert all(torch.equal(before[k], v) for k, v in stage.state_dict().items())


def test_lr_schedule_warms_up_then_anneals_by_batches_or_by_time():
    from r1det.detection.pretrain.schedule import lr_factor

    assert lr_factor(0, 1000, 10) == pytest.approx(0.1) and lr_factor(9, 1000, 10) == pytest.approx(1.0)
    assert lr_factor(10, 1000, 10) == pytest.approx(1.0) and lr_factor(1000, 1000, 10) == pytest.approx(0.05)
    assert lr_factor(20, 1000, 10, time_fraction=1.0) == pytest.approx(0.05)  # the time cap is reached
    assert lr_factor(505, 1000, 10, time_fraction=0.1) == pytest.approx(0.525)  # batches lead: halfway


def test_frames_without_objects_train_as_negatives(backbone):
    from r1det.detection.pretrain.data import LabelledFrame

    empty = LabelledFrame(np.full((240, 320, 3), 90, np.uint8), np.zeros((0, 4)), [], "table")
    cache = build_cache(iter([empty, next(synthetic_frames(1, seed=8, classes=["ellipse_1"]))]), backbone, 32)
    t = make_targets(cache, [0], {"ellipse_1": 0})
    assert t[0]["boxes"].shape == (0, 4) and t[0]["labels"].shape == (0,)
    stage = OfflineStage(["ellipse_1"])
    stage.train()
    trunk, sizes = cache.batch([0, 1])
    losses = stage(trunk, sizes, make_targets(cache, [0, 1], {"ellipse_1": 0}))
    assert all(torch.isfinite(v) for v in losses.values())


def test_config_validation():
    with pytest.raises(ValueError, match="data"):
        PretrainConfig(data="imagenet")
    with pytest.raises(ValueError, match="positive"):
        PretrainConfig(frames=0)
    with pytest.raises(ValueError, match="shifted_tables"):
        SimSceneConfig(shifted_tables=1.5)


def test_pretrain_main_end_to_end_writes_loadable_weights(tmp_path):
    out = tmp_path / "models"
    rc = main(["--data", "synthetic", "--frames", "8", "--epochs", "1", "--eval-frames", "4", "--out", str(out),
               "--cache-dir", str(tmp_path / "cache"), "--shifted-tables", "0.25", "--table-shift", "viewpoint,poses"])
    assert rc == 0
    assert sorted(p.name for p in out.iterdir()) == ["MODEL_CARD.md", "offline_stage.pt", "offline_stage_metrics.json"]
    loaded = load_stage(out / "offline_stage.pt")
    assert set(loaded.stage.classes) <= set(synthetic_class_names()[:12])  # pre-training split only
    metrics = json.loads((out / "offline_stage_metrics.json").read_text())
    assert metrics["data"]["train_frames"] == 8 and len(metrics["losses"]) == 1
    assert metrics["config"]["scenes"]["table_shift"] == ["viewpoint", "poses"]
    assert metrics["config"]["scenes"]["shifted_tables"] == 0.25
    assert metrics["data"]["train_scenes"] == 8 and metrics["losses"][0]["batches"] == 2
    assert set(metrics["recall"]) == {"handheld", "table", "table_shifted"}
    assert 0.0 <= metrics["recall"]["table"]["recall"] <= 1.0
    assert loaded.normalizer.mean_norm == pytest.approx(metrics["normalizer"]["mean_norm"])
    card = (out / "MODEL_CARD.md").read_text()
    assert "Proposal recall" in card and "| 1 |" in card
    assert len(list((tmp_path / "cache").iterdir())) == 4  # train + three test caches, reused by --eval-only
    assert main(["--data", "synthetic", "--frames", "8", "--eval-frames", "4", "--out", str(out),
                 "--cache-dir", str(tmp_path / "cache"), "--shifted-tables", "0.25", "--table-shift", "viewpoint,poses",
                 "--eval-only"]) == 0
    again = json.loads((out / "offline_stage_recall.json").read_text())
    assert again["table"]["recall"] == pytest.approx(metrics["recall"]["table"]["recall"])


@pytest.mark.parametrize("share", [0.0, 1.0])
def test_the_shifted_share_of_pretraining_tables_has_the_pretraining_shift_on(share):
    from r1det.detection.pretrain.data import PRETRAIN_TABLE_SHIFT, sim_frames
    from r1det.sim import Catalog, SimConfig, Simulator

    names = [o.name for o in Catalog(seed=0).pretrain]
    scenes = SimSceneConfig(width=160, height=120, frames_per_scene=1, steps_between=1, shifted_tables=share)
    with Simulator(SimConfig(width=160, height=120, seed=0, catalog_seed=0)) as sim:
        shifts = set()
        for frame in sim_frames(sim, "table", names, 3, seed=5, config=scenes):
            assert set(frame.labels) <= set(names)  # never a test object, nor a box of a hidden one
            shifts.add(sim.scene.shift)
    assert shifts == {PRETRAIN_TABLE_SHIFT if share else ()}
    assert "clutter" not in PRETRAIN_TABLE_SHIFT  # its distractors carry no box: the RPN would learn them as background
