"""Feature normalisation f' = (f - mu) * 20 / mean_norm."""

from __future__ import annotations

import pytest
import torch

from r1det.detection.offline.normalization import FeatureNormalizer


def test_reference_features_get_mean_norm_20_and_zero_mean():
    gen = torch.Generator().manual_seed(0)
    feats = torch.rand(500, 64, generator=gen) * 7 + 3
    norm = FeatureNormalizer().fit(feats)
    out = norm(feats)
    assert out.shape == feats.shape and out.dtype == feats.dtype
    assert torch.linalg.vector_norm(out, dim=1).mean() == pytest.approx(20.0, rel=1e-4)
    assert out.mean(0).abs().max() < 1e-3
    torch.testing.assert_close(norm(feats.double()), out.double(), rtol=1e-5, atol=1e-5)
    assert norm(torch.zeros(0, 64)).shape == (0, 64)


def test_inplace_and_state(tmp_path):
    feats = torch.randn(50, 8)
    norm = FeatureNormalizer().fit(feats)
    expected = norm(feats)
    copy = feats.clone()
    assert norm(copy, inplace=True) is copy
    torch.testing.assert_close(copy, expected)
    torch.save(norm.state_dict(), tmp_path / "n.pt")
    other = FeatureNormalizer()
    other.load_state_dict(torch.load(tmp_path / "n.pt", weights_only=True))
    torch.testing.assert_close(other(feats), expected)
    assert other.feature_dim == 8


def test_errors():
    with pytest.raises(RuntimeError, match="not fitted"):
        FeatureNormalizer()(torch.zeros(2, 3))
    with pytest.raises(ValueError, match="N >= 1"):
        FeatureNormalizer().fit(torch.zeros(0, 3))
    with pytest.raises(ValueError, match="identical"):
        FeatureNormalizer().fit(torch.ones(5, 3))
    with pytest.raises(ValueError, match=r"\[N, 3\]"):
        FeatureNormalizer().fit(torch.randn(5, 3))(torch.zeros(2, 4))
    with pytest.raises(ValueError, match="invalid FeatureNormalizer state"):
        FeatureNormalizer().load_state_dict({"mean": torch.zeros(3)})
