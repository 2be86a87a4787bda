"""The trunk's tuned blocks (OfflineStageConfig.tuned_levels): the same features as the trunk until trained, trained
with the stage, stored in its file, fused at inference, loaded by the fine-tuning baseline."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from r1det.bench.faster_rcnn import build_faster_rcnn
from r1det.detection.offline.backbone import EfficientNetLite0Backbone, images_to_tensor
from r1det.detection.offline.extractor import ExtractorConfig, FeatureExtractor
from r1det.detection.offline.feature_stats import PretrainNormalizer
from r1det.detection.offline.stage import OfflineStage, OfflineStageConfig
from r1det.detection.offline.trunk_tail import TrunkTail
from r1det.detection.offline.weights import load_stage, save_stage
from r1det.detection.pretrain.config import PretrainConfig
from r1det.detection.pretrain.data import build_cache, synthetic_class_names, synthetic_frames
from r1det.detection.pretrain.loop import train_stage

torch.set_num_threads(2)


@pytest.fixture(scope="module")
def backbone() -> EfficientNetLite0Backbone:
    return EfficientNetLite0Backbone()


def _images(n: int, seed: int = 0) -> list[np.ndarray]:
    return [f.image for f in synthetic_frames(n, seed)]


def _perturbed(stage: OfflineStage, seed: int = 0) -> OfflineStage:
    """``stage`` with its tail's weights moved (as training would move them)."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in stage.trunk_tail.parameters():
            p.add_(0.05 * p.abs().mean() * torch.randn(p.shape, generator=gen))
    return stage


@pytest.mark.parametrize("levels", [("s32",), ("s16", "s32")])
def test_untrained_tail_gives_the_trunk_its_own_levels(backbone, levels):
    x = images_to_tensor(_images(2))
    full = backbone(x)
    tail = TrunkTail(backbone, levels)
    assert tail.input_level == {"s32": "s16", "s16": "s8"}[levels[0]]
    with torch.no_grad():
        done = tail.complete({"s8": full["s8"], "s16": full["s16"]} if levels == ("s32",) else {"s8": full["s8"]})
    assert list(done) == ["s8", "s16", "s32"]
    for lv in full:
        torch.testing.assert_close(done[lv], full[lv], rtol=0, atol=0)
    assert all(p.requires_grad for p in tail.parameters())
    assert not any(p.requires_grad for p in backbone.parameters())  # copies: the trunk stays frozen
    tail.train()
    assert not tail.training  # BatchNorm keeps the ImageNet statistics


def test_tail_replaces_given_tuned_levels_and_needs_its_input(backbone):
    full = backbone(images_to_tensor(_images(1)))
    tail = TrunkTail(backbone, ("s32",))
    stale = {"s8": full["s8"], "s16": full["s16"], "s32": torch.zeros_like(full["s32"])}
    with torch.no_grad():
        torch.testing.assert_close(tail.complete(stale)["s32"], full["s32"], rtol=0, atol=0)
    with pytest.raises(ValueError, match="needs the 's16' level"):
        tail.complete({"s8": full["s8"]})
    with pytest.raises(ValueError, match="tuned trunk levels"):
        TrunkTail(backbone, ("s8", "s16", "s32"))
    with pytest.raises(ValueError, match="tuned_levels"):
        OfflineStageConfig(tuned_levels=("s16",))


def test_stage_with_a_tuned_tail_trains_it(backbone):
    cache = build_cache(synthetic_frames(8, seed=3), backbone, 32)
    torch.manual_seed(0)
    stage = OfflineStage(synthetic_class_names(), OfflineStageConfig(tuned_levels=("s32",)))
    assert stage.frozen_levels == ("s8", "s16")
    before = {k: v.clone() for k, v in stage.trunk_tail.state_dict().items()}
    frozen = {k: v.clone() for k, v in backbone.state_dict().items()}
    train_stage(stage, cache, PretrainConfig(data="synthetic", epochs=1, batch_size=4, warmup_iters=1))
    after = stage.trunk_tail.state_dict()
    moved = [k for k in before if before[k].is_floating_point() and not torch.equal(before[k], after[k])]
    assert any(k.endswith("_project_conv.weight") for k in moved), moved
    # BatchNorm's running statistics stay the ImageNet ones; the trunk itself is not touched
    assert all(torch.equal(before[k], after[k]) for k in before if "running_" in k)
    assert all(torch.equal(v, backbone.state_dict()[k]) for k, v in frozen.items())


def test_tuned_stage_round_trips_and_runs_fused_in_the_extractor(tmp_path, backbone):
    torch.manual_seed(0)
    stage = _perturbed(OfflineStage(["a", "b"], OfflineStageConfig(tuned_levels=("s16", "s32"))))
    norm = PretrainNormalizer.from_stats(torch.zeros(stage.feature_dim), 5.0)
    save_stage(tmp_path / "w.pt", stage, norm, {})
    loaded = load_stage(tmp_path / "w.pt")
    assert loaded.stage.config.tuned_levels == ("s16", "s32")
    state = loaded.stage.trunk_tail.state_dict()
    for k, v in stage.trunk_tail.state_dict().items():  # stored as float16
        torch.testing.assert_close(state[k], v.half().float() if v.is_floating_point() else v)

    images = _images(2, seed=4)
    cfg = ExtractorConfig(head_dtype="float32")
    fused = FeatureExtractor(loaded.stage, norm, config=cfg)
    plain = FeatureExtractor(loaded.stage, norm, config=ExtractorConfig(head_dtype="float32", fuse_backbone=False))
    assert fused.backbone.levels == ("s8",) and fused.tail is not None and plain.tail is None
    for (pf, ff), (pp, fp) in zip(fused.extract(images), plain.extract(images)):
        torch.testing.assert_close(pf, pp, rtol=1e-4, atol=1e-2)
        torch.testing.assert_close(ff, fp, rtol=1e-3, atol=1e-3)
    # the tuned weights are the ones used: the same stage with the ImageNet blocks gives other features
    untuned = OfflineStage(["a", "b"], OfflineStageConfig(tuned_levels=("s16", "s32")))
    untuned.load_state_dict({k: v for k, v in loaded.stage.state_dict().items() if not k.startswith("trunk_tail.")},
                            strict=False)
    boxes = [torch.tensor([[40.0, 40, 160, 160]])] * 2
    tuned_f = fused.extract(images, "test", boxes)[0][1][0]
    imagenet_f = FeatureExtractor(untuned, norm, config=cfg).extract(images, "test", boxes)[0][1][0]
    assert not torch.allclose(tuned_f, imagenet_f, atol=1e-2)


def test_old_stage_config_without_tuned_levels_loads():
    d = OfflineStageConfig().to_dict()
    d.pop("tuned_levels")
    assert OfflineStageConfig.from_dict(d).tuned_levels == ()


def test_baseline_trunk_gets_the_tuned_blocks(backbone):
    torch.manual_seed(0)
    stage = _perturbed(OfflineStage(["a", "b"], OfflineStageConfig(tuned_levels=("s32",))), seed=1)
    model = build_faster_rcnn(stage, num_classes=3)
    trunk_state = model.backbone.trunk.net.state_dict()
    for k, v in stage.trunk_tail.backbone_state().items():
        torch.testing.assert_close(trunk_state[k], v, rtol=0, atol=0)
    assert torch.equal(trunk_state["_blocks.10._project_conv.weight"],
                       backbone.net.state_dict()["_blocks.10._project_conv.weight"])  # below the tail: ImageNet's
    with pytest.raises(ValueError, match="not block weights"):
        EfficientNetLite0Backbone().load_blocks({"_conv_stem.weight": torch.zeros(1)})


def test_pretrain_tune_trunk_ships_the_blocks(tmp_path):
    from r1det.detection.pretrain.train import main

    out = tmp_path / "models"
    assert main(["--data", "synthetic", "--frames", "8", "--epochs", "1", "--eval-frames", "4", "--out", str(out),
                 "--tune-trunk", "s32", "--trunk-lr-factor", "0.5"]) == 0
    loaded = load_stage(out / "offline_stage.pt")
    assert loaded.stage.config.tuned_levels == ("s32",)
    imagenet = EfficientNetLite0Backbone().net.state_dict()
    tuned = loaded.stage.trunk_tail.backbone_state()
    assert sorted({k.split(".")[1] for k in tuned}, key=int) == [str(i) for i in range(11, 16)]
    assert any(not torch.equal(v, imagenet[k].half().float()) for k, v in tuned.items() if "running_" not in k)
    card = (out / "MODEL_CARD.md").read_text()
    assert "Its blocks of levels s32 (blocks 11-15) were trained\nwith the stage at 0.5x its learning rate" in card
    assert loaded.metadata["config"]["trunk_lr_factor"] == 0.5
