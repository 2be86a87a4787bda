"""Minibootstrap keeps hard negatives, evicts easy ones, and yields a separating classifier."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from r1det.detection.online.config import FalkonConfig, FalkonOptions, MinibootstrapConfig
from r1det.detection.online.minibootstrap import Minibootstrap, negative_mask, select_centres

D = 4


def make_data(seed: int = 0, hard_radius: float | None = 2.0):
    """Positives in a tight cluster at +c; 900 easy negatives in a cluster at -c, far away; 100 hard
    negatives (rows 900..999): on a shell of ``hard_radius`` around c, or, when None, drawn from the
    positives' own distribution (label noise no classifier can push below -0.9)."""
    gen = torch.Generator().manual_seed(seed)
    centre = torch.zeros(D)
    centre[0] = 10.0
    positives = centre + 0.3 * torch.randn(60, D, generator=gen)
    easy = -centre + 0.5 * torch.randn(900, D, generator=gen)
    if hard_radius is None:
        hard = centre + 0.3 * torch.randn(100, D, generator=gen)
    else:
        direction = torch.randn(100, D, generator=gen)
        hard = centre + hard_radius * direction / direction.norm(dim=1, keepdim=True)
    return positives, torch.cat([easy, hard])


CONFIG = MinibootstrapConfig(
    n_batches=5, batch_size=200, falkon=FalkonConfig(sigma=1.5, penalty=1e-3, n_centres=200, max_iter=100)
)


@pytest.mark.parametrize("cache_bytes", [0, 1 << 28])  # eviction scores predicted / fitted values
def test_hard_negatives_kept_easy_evicted(cache_bytes):
    positives, negatives = make_data(hard_radius=None)
    falkon = dataclasses.replace(CONFIG.falkon, options=FalkonOptions(kernel_cache_bytes=cache_bytes))
    result = Minibootstrap(dataclasses.replace(CONFIG, falkon=falkon)).fit(positives, negatives)
    kept = set(result.hard_negative_indices.tolist())
    hard = set(range(900, 1000))
    assert result.n_batches == 5 and len(result.cache_sizes) == 5
    assert kept >= hard  # every hard one is in the 5 x 200 used negatives and stays cached
    assert len(kept - hard) <= 10  # of the ~900 easy ones, ~180 entered with batch 1: evicted
    assert result.cache_sizes[0] == 200 and result.cache_sizes[-1] <= 110
    scores = result.classifier.predict(negatives[result.hard_negative_indices])
    assert (scores >= CONFIG.easy_threshold - 1e-4).float().mean() > 0.9


def test_classifier_separates():
    positives, negatives = make_data()
    pos_test, neg_test = make_data(seed=1)
    clf = Minibootstrap(CONFIG).fit(positives, negatives).classifier
    assert (clf.predict(pos_test) > 0).float().mean() > 0.95
    assert (clf.predict(neg_test[:900]) < 0).all()
    assert (clf.predict(neg_test[900:]) < 0).float().mean() > 0.95  # the shell around the positives too


def test_fewer_negatives_than_batches():
    positives, negatives = make_data()
    cfg = dataclasses.replace(CONFIG, n_batches=10, batch_size=300)
    result = Minibootstrap(cfg).fit(positives, negatives[:650])
    assert result.n_batches == 3
    assert (result.hard_negative_indices < 650).all()
    pos_test, neg_test = make_data(seed=1)
    assert (result.classifier.predict(pos_test) > 0).all()
    assert (result.classifier.predict(neg_test[:900]) < 0).all()


def test_centres_half_and_half():
    gen = torch.Generator().manual_seed(0)
    pos, neg = torch.ones(10, 3), -torch.ones(500, 3)
    c = select_centres(pos, neg, 100, gen)
    assert c.shape == (60, 3)  # 10 positives (all there are) + 50 negatives
    assert (c[:, 0] > 0).sum() == 10
    assert select_centres(pos, neg[:5], 100, gen).shape == (15, 3)


def test_negative_mask():
    proposals = torch.tensor([[0.0, 0, 10, 10], [1, 1, 11, 11], [50, 50, 60, 60], [0, 0, 10, 30]])
    gt = torch.tensor([[0.0, 0, 10, 10]])
    assert negative_mask(proposals, gt, 0.3).tolist() == [False, False, True, False]
    assert negative_mask(proposals, torch.zeros(0, 4)).tolist() == [True] * 4
    assert negative_mask(torch.zeros(0, 4), gt).shape == (0,)
    with pytest.raises(ValueError, match=r"\[N, 4\]"):
        negative_mask(torch.zeros(3), gt)


def test_errors():
    mb = Minibootstrap(CONFIG)
    with pytest.raises(ValueError, match="positives"):
        mb.fit(torch.zeros(0, D), torch.zeros(5, D))
    with pytest.raises(ValueError, match="negatives"):
        mb.fit(torch.zeros(3, D), torch.zeros(0, D))
    with pytest.raises(ValueError, match="share D"):
        mb.fit(torch.zeros(3, D), torch.zeros(5, D + 1))
    with pytest.raises(ValueError, match="easy_threshold"):
        MinibootstrapConfig(hard_threshold=-1.0, easy_threshold=-0.5)
    with pytest.raises(ValueError, match="positive_iou"):
        MinibootstrapConfig(positive_iou=0.2)  # below negative_iou: a proposal would be both
    with pytest.raises(ValueError, match="positive_iou"):
        MinibootstrapConfig(positive_iou=1.5)
