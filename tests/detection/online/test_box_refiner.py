"""RLS box refiner: encoding, sample selection, and recovery of a linearly encoded offset."""

from __future__ import annotations

import pytest
import torch
from torchvision.models.detection._utils import BoxCoder
from torchvision.ops import box_iou

from r1det.detection.online.box_refiner import BoxRefiner, decode_boxes, encode_boxes, match_regression_samples
from r1det.detection.online.config import RefinerConfig


def random_boxes(n: int, gen: torch.Generator) -> torch.Tensor:
    xy = torch.rand(n, 2, generator=gen) * 200
    wh = 20 + torch.rand(n, 2, generator=gen) * 80
    return torch.cat([xy, xy + wh], dim=1)


def test_encode_matches_torchvision_and_decode_inverts():
    gen = torch.Generator().manual_seed(0)
    p, g = random_boxes(50, gen), random_boxes(50, gen)
    d = encode_boxes(p, g)
    torch.testing.assert_close(d, BoxCoder((1.0, 1.0, 1.0, 1.0)).encode_single(g, p))
    torch.testing.assert_close(decode_boxes(p, d), g, rtol=1e-4, atol=1e-3)
    assert encode_boxes(torch.zeros(0, 4), torch.zeros(0, 4)).shape == (0, 4)
    assert decode_boxes(torch.zeros(0, 4), torch.zeros(0, 4)).shape == (0, 4)


def test_match_regression_samples():
    gt = torch.tensor([[0.0, 0, 10, 10], [100, 100, 120, 120]])
    props = torch.tensor([[0.0, 0, 10, 10], [0, 0, 10, 11], [50, 50, 60, 60], [101, 100, 121, 120]])
    idx, matched = match_regression_samples(props, gt, 0.6)
    assert idx.tolist() == [0, 1, 3]
    torch.testing.assert_close(matched, gt[[0, 0, 1]])
    idx, matched = match_regression_samples(props, torch.zeros(0, 4))
    assert idx.numel() == 0 and matched.shape == (0, 4)
    idx, matched = match_regression_samples(torch.zeros(0, 4), gt)
    assert idx.numel() == 0 and matched.shape == (0, 4)


def test_recovers_linearly_encoded_offset():
    gen = torch.Generator().manual_seed(1)
    gt = random_boxes(2000, gen)
    # proposals: GT shifted and rescaled by a random offset the features encode linearly
    true_deltas = torch.cat([0.15 * torch.randn(2000, 2, generator=gen), 0.1 * torch.randn(2000, 2, generator=gen)], 1)
    proposals = decode_boxes(gt, -true_deltas)  # so that encode(proposals, gt) is close to true_deltas
    targets = encode_boxes(proposals, gt)
    P = torch.randn(4, 32, generator=gen)
    features = (targets / targets.std(0)) @ P * 10 + 5 + 0.01 * torch.randn(2000, 32, generator=gen)
    refiner = BoxRefiner(RefinerConfig(penalty=1000.0)).fit(features, proposals, gt)
    refined = refiner.predict(features, proposals)
    iou_before = box_iou(proposals, gt).diagonal()
    iou_after = box_iou(refined, gt).diagonal()
    assert iou_before.mean() < 0.8
    assert iou_after.min() > 0.97
    assert refiner.predict(torch.zeros(0, 32), torch.zeros(0, 4)).shape == (0, 4)


def test_clip_state_and_errors(tmp_path):
    gen = torch.Generator().manual_seed(2)
    feats, boxes = torch.randn(10, 6, generator=gen), random_boxes(10, gen)
    refiner = BoxRefiner().fit(feats, boxes, boxes)  # zero targets: the GT itself only
    torch.testing.assert_close(refiner.predict(feats, boxes), boxes, rtol=1e-5, atol=1e-3)
    clipped = refiner.predict(feats, boxes, image_size=(50, 40))
    assert clipped[:, 0::2].max() <= 50 and clipped[:, 1::2].max() <= 40
    torch.save(refiner.state_dict(), tmp_path / "r.pt")
    other = BoxRefiner()
    other.load_state_dict(torch.load(tmp_path / "r.pt", weights_only=True))
    torch.testing.assert_close(other.predict(feats, boxes), refiner.predict(feats, boxes))
    with pytest.raises(RuntimeError, match="before fit"):
        BoxRefiner().predict(feats, boxes)
    with pytest.raises(ValueError, match="N >= 1"):
        BoxRefiner().fit(torch.zeros(0, 6), torch.zeros(0, 4), torch.zeros(0, 4))
    with pytest.raises(ValueError, match=r"\[N, 4\]"):
        BoxRefiner().fit(feats, boxes[:, :3], boxes)
    with pytest.raises(ValueError, match="features are expected"):
        refiner.predict(torch.zeros(10, 7), boxes)
    with pytest.raises(ValueError, match="invalid BoxRefiner state"):
        other.load_state_dict({})
