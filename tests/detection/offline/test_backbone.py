"""Frozen EfficientNet-Lite0 trunk: weights, freezing, output levels, determinism, ImageNet sanity."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from efficientnet_lite_pytorch import EfficientNet

from r1det.detection.offline.backbone import EfficientNetLite0Backbone, default_weights_path, images_to_tensor

torch.set_num_threads(2)
H, W = 240, 320


@pytest.fixture(scope="module")
def backbone() -> EfficientNetLite0Backbone:
    return EfficientNetLite0Backbone()


def checkerboard(cell: int = 20) -> np.ndarray:
    yy, xx = np.mgrid[:H, :W]
    return ((((yy // cell) + (xx // cell)) % 2) * 255).astype(np.uint8)[..., None].repeat(3, axis=2)


def test_weights_file_is_shipped_and_loads_every_key(backbone):
    state = torch.load(default_weights_path(), map_location="cpu", weights_only=True)
    own = backbone.net.state_dict()
    assert set(state) == set(own)  # no missing, no unexpected keys
    for key in ("_conv_stem.weight", "_blocks.10._bn2.running_mean", "_fc.weight"):
        assert torch.equal(own[key], state[key])


def test_trunk_is_frozen(backbone):
    assert not any(p.requires_grad for p in backbone.parameters())
    backbone.train()
    assert not backbone.training and not any(m.training for m in backbone.modules())
    before = backbone.net._bn0.running_mean.clone()
    backbone(torch.randn(2, 3, 64, 64))
    assert torch.equal(before, backbone.net._bn0.running_mean)


def test_levels_have_the_documented_shapes_and_strides(backbone):
    out = backbone(images_to_tensor([checkerboard(), checkerboard(7)]))
    assert list(out) == ["s8", "s16", "s32"]
    assert backbone.strides == {"s8": 8, "s16": 16, "s32": 32}
    for name, t in out.items():
        s = backbone.strides[name]
        assert t.shape == (2, backbone.channels[name], -(-H // s), -(-W // s))
    assert backbone.channels == {"s8": 40, "s16": 112, "s32": 320}


def test_subset_of_levels():
    b = EfficientNetLite0Backbone(levels=("s16",))
    out = b(torch.zeros(1, 3, 64, 96))
    assert list(out) == ["s16"] and out["s16"].shape == (1, 112, 4, 6)


def test_features_are_deterministic_and_not_degenerate(backbone):
    rng = np.random.default_rng(0)
    ims = [checkerboard(), rng.integers(0, 256, (H, W, 3), dtype=np.uint8)]
    a = backbone(images_to_tensor(ims))["s16"]
    b = backbone(images_to_tensor(ims))["s16"]
    assert torch.equal(a, b)
    assert torch.isfinite(a).all()
    assert (a.std(dim=(2, 3)) > 1e-3).float().mean() > 0.5  # most channels respond
    assert (a[0] - a[1]).abs().mean() > 0.05  # different images, different features


def test_imagenet_head_recognises_a_checkerboard(backbone):
    """The ImageNet classifier calls a 20 px checkerboard 'window screen' (class 904), also mirrored and
    slightly dimmed; an untrained network is near-uniform. This fails if the weights or the
    (x - 127) / 128 preprocessing are wrong."""
    board = checkerboard()
    x = images_to_tensor([board, board[:, ::-1].copy(), (board * 0.9 + 10).astype(np.uint8)])
    probs = backbone.classify(x).softmax(dim=1)
    assert probs.argmax(dim=1).tolist() == [904, 904, 904]
    assert probs.max(dim=1).values.min() > 0.05  # 50x the uniform 1/1000
    untrained = EfficientNet.from_name("efficientnet-lite0", image_size=None).eval()
    with torch.no_grad():
        assert untrained(x).softmax(dim=1).max() < 0.01


def test_images_to_tensor_normalises_and_rejects_bad_input():
    t = images_to_tensor([np.full((4, 5, 3), 255, np.uint8), np.zeros((4, 5, 3), np.uint8)])
    assert t.shape == (2, 3, 4, 5) and t.dtype == torch.float32
    assert torch.allclose(t[0], torch.full((3, 4, 5), 128 / 128))
    assert torch.allclose(t[1], torch.full((3, 4, 5), -127 / 128))
    with pytest.raises(ValueError, match="non-empty list"):
        images_to_tensor([])
    with pytest.raises(ValueError, match=r"images\[0\]"):
        images_to_tensor([np.zeros((4, 5, 3), np.float32)])
    with pytest.raises(ValueError, match="same size"):
        images_to_tensor([np.zeros((4, 5, 3), np.uint8), np.zeros((5, 4, 3), np.uint8)])
    with pytest.raises(ValueError, match="levels"):
        EfficientNetLite0Backbone(levels=("s4",))


def test_fused_copy_gives_the_same_features_without_batchnorm():
    from efficientnet_lite_pytorch.utils import Conv2dDynamicSamePadding
    from torch import nn

    backbone = EfficientNetLite0Backbone()
    fused = backbone.fused_for_inference()
    assert not any(isinstance(m, nn.BatchNorm2d) for m in fused.modules())
    same_pad = [m for m in fused.modules() if isinstance(m, Conv2dDynamicSamePadding)]
    assert same_pad and all(tuple(m.stride) == (2, 2) for m in same_pad)  # only the asymmetric ones are left
    assert all(m.inplace for m in fused.modules() if isinstance(m, nn.ReLU6))
    # the original is untouched
    assert sum(isinstance(m, nn.BatchNorm2d) for m in backbone.modules()) == 49
    assert not any(m.inplace for m in backbone.modules() if isinstance(m, nn.ReLU6))
    # odd sizes too: TF "same" padding is asymmetric there at stride 2, symmetric at stride 1
    for shape in ((2, 3, 64, 96), (1, 3, 75, 101)):
        x = torch.randn(*shape, generator=torch.Generator().manual_seed(0))
        with torch.no_grad():
            ref, out = backbone(x), fused(x.contiguous(memory_format=torch.channels_last))
        for level in ref:
            assert out[level].shape == ref[level].shape
            assert (out[level] - ref[level]).norm() < 1e-4 * ref[level].norm()
