"""FeatureExtractor: output contract of the on-line stage, determinism, weights round trip, shipped weights."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from r1det.detection.offline.backbone import EfficientNetLite0Backbone
from r1det.detection.offline.extractor import ExtractorConfig, FeatureExtractor, shipped_weights_path
from r1det.detection.offline.feature_stats import PretrainNormalizer
from r1det.detection.offline.stage import OfflineStage
from r1det.detection.offline.weights import load_stage, round_to_storage, save_stage
from r1det.detection.pretrain.data import synthetic_frames
from r1det.detection.pretrain.recall import proposal_recall

torch.set_num_threads(2)


@pytest.fixture(scope="module")
def backbone() -> EfficientNetLite0Backbone:
    return EfficientNetLite0Backbone()


@pytest.fixture(scope="module")
def extractor(backbone) -> FeatureExtractor:
    torch.manual_seed(0)
    stage = OfflineStage(["a", "b", "c"])
    # float32 head: these tests compare features to 1e-5 (test_bfloat16_head_is_close covers bfloat16)
    return FeatureExtractor(stage, PretrainNormalizer.from_stats(torch.zeros(stage.feature_dim), 5.0), backbone,
                            ExtractorConfig(test_proposals=300, head_dtype="float32"))


def frames(n: int, seed: int = 0, size=(240, 320)) -> list[np.ndarray]:
    return [f.image for f in synthetic_frames(n, seed, size)]


def test_extract_returns_proposals_and_features_per_image(extractor):
    images = frames(3)
    for mode, limit in (("test", 300), ("train", 500)):
        out = extractor.extract(images, mode=mode)
        assert len(out) == 3
        for props, feats in out:
            assert props.dtype == torch.float32 and feats.dtype == torch.float32
            assert props.ndim == 2 and props.shape[1] == 4 and 0 < len(props) <= limit
            assert feats.shape == (len(props), extractor.feature_dim) == (len(props), 1024)
            assert torch.isfinite(feats).all()
    assert len(extractor.extract(images, mode="train")[0][0]) > len(extractor.extract(images, mode="test")[0][0])


def test_proposals_are_valid_boxes_inside_the_image(extractor):
    images = frames(2) + frames(1, seed=5, size=(180, 250))  # two sizes in one call
    for im, (props, _) in zip(images, extractor.extract(images)):
        h, w = im.shape[:2]
        assert (props[:, 0] >= 0).all() and (props[:, 1] >= 0).all()
        assert (props[:, 2] <= w).all() and (props[:, 3] <= h).all()
        assert (props[:, 2] > props[:, 0]).all() and (props[:, 3] > props[:, 1]).all()


def test_extract_is_deterministic_and_test_mode_is_the_best_of_train_mode(extractor):
    images = frames(2, seed=3)
    a, b = extractor.extract(images), extractor.extract(images)
    for (pa, fa), (pb, fb) in zip(a, b):
        assert torch.equal(pa, pb) and torch.equal(fa, fb)
    train = extractor.extract(images, mode="train")
    for (pt, ft), (ps, fs) in zip(train, a):
        assert torch.equal(pt[: len(ps)], ps)
        assert torch.allclose(ft[: len(fs)], fs, atol=1e-5)


def test_given_boxes_come_first_unchanged_then_the_proposals(extractor):
    images = frames(2, seed=4)
    gt = [torch.tensor([[10.0, 20.0, 60.0, 90.0], [100.5, 50.0, 200.0, 120.0]]), torch.zeros((0, 4))]
    plain = extractor.extract(images, mode="train")
    withgt = extractor.extract(images, mode="train", boxes=gt)
    (p0, f0), (p1, f1) = withgt
    assert torch.equal(p0[:2], gt[0]) and torch.equal(p0[2:], plain[0][0])
    assert torch.allclose(f0[2:], plain[0][1], atol=1e-5)
    assert torch.equal(p1, plain[1][0])  # no boxes for image 1: only the proposals
    alone = extractor.extract(images[:1], boxes=[gt[0][1:]])[0]  # a box's feature does not depend on its batch
    assert torch.allclose(alone[1][0], f0[1], atol=1e-5)
    with pytest.raises(ValueError, match="box sets"):
        extractor.extract(images, boxes=gt[:1])
    with pytest.raises(ValueError, match=r"boxes\[0\]"):
        extractor.extract(images, boxes=[torch.zeros(4), torch.zeros((0, 4))])


def test_a_larger_camera_is_seen_at_the_pretraining_scale(extractor):
    """A 640x480 frame is shrunk to 320x240 before the backbone (torchvision's min_size/max_size rule), so
    it gives the 320x240 frame's proposals, in its own pixels, and the same features."""
    small = frames(1, seed=6)[0]
    large = small.repeat(2, axis=0).repeat(2, axis=1)  # 480x640, area-averaged back to exactly `small`
    gt = torch.tensor([[20.0, 30.0, 200.0, 310.0]])
    (ps, fs), = extractor.extract([small], mode="train", boxes=[gt / 2])
    (pl, fl), = extractor.extract([large], mode="train", boxes=[gt])
    assert torch.equal(pl[:1], gt)  # the given box exactly as given
    assert torch.allclose(pl, ps * 2, atol=1e-4) and torch.allclose(fl, fs, atol=1e-5)
    assert (pl[:, 2] <= 640).all() and (pl[:, 3] <= 480).all()
    with pytest.raises(ValueError, match="min_size"):
        ExtractorConfig(min_size=400, max_size=320)


def test_satisfies_the_online_stage_protocol(extractor):
    from r1det.detection.offline.extractor_protocol import ProposalFeatures as Protocol
    from r1det.detection.offline.normalization import FeatureNormalizer

    assert isinstance(extractor, Protocol)
    assert isinstance(extractor.normalizer, FeatureNormalizer) and extractor.normalizer.fitted
    assert isinstance(extractor.feature_dim, int)


def test_roi_features_of_no_boxes(extractor):
    trunk, sizes = extractor.trunk(frames(1))
    feats, _ = extractor.stage.propose(trunk, sizes)
    out = extractor.stage.roi_features(feats, [torch.zeros((0, 4))], sizes)
    assert len(out) == 1 and out[0].shape == (0, 1024)


def test_extract_edge_cases(extractor):
    assert extractor.extract([]) == []
    with pytest.raises(ValueError, match="mode"):
        extractor.extract(frames(1), mode="val")
    with pytest.raises(ValueError, match="uint8"):
        extractor.extract([np.zeros((10, 10, 3), np.float32)])
    with pytest.raises(ValueError):
        ExtractorConfig(test_proposals=0)


def test_bfloat16_head_is_close_to_float32(extractor):
    images = frames(2, seed=6)
    low = FeatureExtractor(extractor.stage, extractor.normalizer, extractor.backbone,
                           ExtractorConfig(test_proposals=300, head_dtype="bfloat16"))
    assert low.head_dtype == torch.bfloat16 and extractor.head_dtype == torch.float32
    # a bfloat16 copy of fc6/fc7, made once; the shared stage keeps its float32 head
    assert all(p.dtype == torch.bfloat16 for p in low.head.parameters())
    assert all(p.dtype == torch.float32 for p in extractor.stage.roi_heads.box_head.parameters())
    for (p32, f32), (p16, f16) in zip(extractor.extract(images), low.extract(images)):
        assert torch.equal(p32, p16)  # proposals do not depend on the head
        assert f16.dtype == torch.float32 and (f16 - f32).norm() < 2e-2 * f32.norm()
    with pytest.raises(ValueError, match="dtype"):
        ExtractorConfig(head_dtype="float16")


def test_int8_head_is_close_to_float32(extractor):
    images = frames(2, seed=6)
    low = FeatureExtractor(extractor.stage, extractor.normalizer, extractor.backbone,
                           ExtractorConfig(test_proposals=300, head_dtype="int8"))
    assert low.head_dtype == torch.qint8
    # fc6/fc7 swapped for int8 copies; the shared stage keeps its float32 head
    assert not any(type(m) is torch.nn.Linear for m in low.head.modules())
    assert all(p.dtype == torch.float32 for p in extractor.stage.roi_heads.box_head.parameters())
    for (p32, f32), (p8, f8) in zip(extractor.extract(images), low.extract(images)):
        assert torch.equal(p32, p8)
        assert f8.dtype == torch.float32 and not torch.equal(f8, f32)
        assert (f8 - f32).norm() < 5e-2 * f32.norm()


def test_normalizer_protocol(extractor):
    n = extractor.normalizer
    assert n.mu.shape == (1024,) and n.mean_norm == 5.0
    f = torch.ones(2, 1024)
    assert torch.allclose(n(f), f * 20 / 5.0)
    fitted = PretrainNormalizer.from_features(torch.randn(100, 8) * 3 + 1)
    assert torch.allclose(fitted(torch.randn(100, 8) * 3 + 1).norm(dim=1).mean(), torch.tensor(20.0), rtol=0.1)


def test_weights_round_trip_atomically(tmp_path, backbone):
    torch.manual_seed(1)
    stage = OfflineStage(["x", "y"])
    round_to_storage(stage)
    norm = PretrainNormalizer.from_stats(torch.arange(1024, dtype=torch.float32), 3.5)
    path = tmp_path / "w" / "offline_stage.pt"
    save_stage(path, stage, norm, {"note": "test"})
    assert [p.name for p in path.parent.iterdir()] == ["offline_stage.pt"]  # no temp file left
    assert path.stat().st_size < 30 * 1024 * 1024
    loaded = load_stage(path)
    assert loaded.stage.classes == ["x", "y"] and loaded.metadata == {"note": "test"}
    assert torch.equal(loaded.normalizer.mu, norm.mu) and loaded.normalizer.mean_norm == 3.5
    images = frames(2, seed=9)
    a = FeatureExtractor(stage, norm, backbone).extract(images)
    b = FeatureExtractor(loaded.stage, loaded.normalizer, backbone).extract(images)
    for (pa, fa), (pb, fb) in zip(a, b):
        assert torch.equal(pa, pb) and torch.allclose(fa, fb, atol=1e-6)
    with pytest.raises(FileNotFoundError, match="r1det pretrain"):
        load_stage(tmp_path / "missing.pt")
    (tmp_path / "bad.pt").write_bytes(b"not a model")
    with pytest.raises(ValueError, match="bad.pt: not an r1det off-line stage weights file"):
        load_stage(tmp_path / "bad.pt")
    torch.save({"format": "something else"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="other.pt: not an r1det off-line stage weights file"):
        load_stage(tmp_path / "other.pt")


def _shipped_or_skip():
    try:
        return shipped_weights_path()
    except FileNotFoundError as e:
        pytest.skip(f"shipped weights absent: {e}")


def test_shipped_weights_reach_high_recall_on_unseen_test_objects():
    """The shipped stage, trained on pre-training instances only, finds the TEST instances' boxes."""
    path = _shipped_or_skip()
    try:
        from r1det.sim import Catalog, SimConfig, Simulator
    except ImportError as e:
        pytest.skip(f"simulator not importable: {e}")
    from r1det.detection.pretrain.data import SimSceneConfig, sim_frames

    extractor = FeatureExtractor.from_weights(path)
    names = [o.name for o in Catalog(seed=0).test]
    sim = Simulator(SimConfig(width=320, height=240, seed=7, catalog_seed=0))
    try:
        scenes = SimSceneConfig(frames_per_scene=2, steps_between=6)
        got = list(sim_frames(sim, "handheld", names[::4], 6, seed=77, config=scenes))
        got += list(sim_frames(sim, "table", names, 6, seed=78, config=scenes, groups=[(1, "A"), (3, "B")], shift=()))
    finally:
        sim.close()
    assert got, "the simulator produced no labelled frames"
    out = extractor.extract([f.image for f in got], mode="test")
    r = proposal_recall([p for p, _ in out], [torch.from_numpy(f.boxes) for f in got], 0.5, 300)
    assert r.total > 0
    assert r.recall >= 0.9, f"recall {r.recall:.3f} ({r.hits}/{r.total})"


def test_pieces_assemble_into_a_torchvision_faster_rcnn(backbone):
    """The fine-tuning baseline: same trunk, copies of the stage's neck/RPN/head, new predictor."""
    from r1det.bench.faster_rcnn import build_faster_rcnn

    torch.manual_seed(2)
    stage = OfflineStage(["a", "b"])
    model = build_faster_rcnn(stage, num_classes=4, trunk=backbone)
    fr = list(synthetic_frames(2, seed=11))
    images = [torch.from_numpy(f.image).permute(2, 0, 1).float() / 255.0 for f in fr]
    targets = [{"boxes": torch.from_numpy(f.boxes), "labels": torch.ones(len(f.boxes), dtype=torch.int64)} for f in fr]
    model.train()
    losses = model(images, targets)
    assert set(losses) == {"loss_objectness", "loss_rpn_box_reg", "loss_classifier", "loss_box_reg"}
    sum(losses.values()).backward()
    assert all(p.grad is None for p in model.backbone.trunk.parameters())  # trunk stays frozen
    assert model.roi_heads.box_head.fc6.weight.grad is not None
    assert stage.roi_heads.box_head.fc6.weight.grad is None  # the stage itself is untouched (copies)
    model.eval()
    with torch.no_grad():
        det = model(images)
    assert det[0]["boxes"].shape[1] == 4 and len(det[0]["boxes"]) <= 100
    with pytest.raises(ValueError, match="num_classes"):
        build_faster_rcnn(stage, num_classes=1, trunk=backbone)
