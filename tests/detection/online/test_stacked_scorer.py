"""One stacked kernel product scores every class as the classifiers do one by one."""

from __future__ import annotations

import pytest
import torch

from r1det.detection.online.falkon import Falkon, GaussianKernel
from r1det.detection.online.stacked_scorer import StackedScorer


def fitted(seed: int, centres: int, sigma: float = 3.0, outputs: int = 1) -> Falkon:
    gen = torch.Generator().manual_seed(seed)
    X = torch.randn(200, 16, generator=gen)
    Y = torch.sign(X[:, seed % 16]) if outputs == 1 else torch.randn(200, outputs, generator=gen)
    return Falkon(GaussianKernel(sigma), 1e-3, centres=centres, maxiter=50, seed=seed).fit(X, Y)


def test_stacked_scores_equal_per_class_predictions():
    classifiers = [fitted(s, m) for s, m in ((0, 40), (1, 75), (2, 13))]  # different centre counts
    X = torch.randn(301, 16, generator=torch.Generator().manual_seed(9))
    expected = torch.stack([c.predict(X) for c in classifiers], dim=1)
    for block_rows in (1024, 64):  # one block, and several
        got = StackedScorer(classifiers, block_rows=block_rows)(X)
        assert got.shape == (301, 3)
        torch.testing.assert_close(got, expected, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("dtype", [torch.bfloat16, torch.qint8])
def test_low_precision_products_stay_close(dtype):
    classifiers = [fitted(s, 60) for s in range(3)]
    X = torch.randn(50, 16, generator=torch.Generator().manual_seed(2))
    exact = StackedScorer(classifiers)(X)
    low = StackedScorer(classifiers, dtype=dtype)(X)
    assert (low - exact).abs().max() < 0.05 * exact.abs().max()
    assert not torch.equal(low, exact)  # it did run in low precision
    assert (low.argmax(1) == exact.argmax(1)).float().mean() > 0.9


def test_stacked_scorer_rejects_what_it_cannot_stack():
    with pytest.raises(ValueError, match="at least one"):
        StackedScorer([])
    with pytest.raises(ValueError, match="kernel width"):
        StackedScorer([fitted(0, 20, sigma=3.0), fitted(1, 20, sigma=4.0)])
    with pytest.raises(ValueError, match="not fitted"):
        StackedScorer([Falkon(GaussianKernel(3.0), 1e-3)])
    with pytest.raises(ValueError, match="outputs"):
        StackedScorer([fitted(0, 20, outputs=2)])
    with pytest.raises(ValueError, match="dtype"):
        StackedScorer([fitted(0, 20)], dtype=torch.float16)
