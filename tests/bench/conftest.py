"""Fixtures of the benchmark tests."""
from __future__ import annotations

import pytest
import torch

from r1det.detection.offline.feature_stats import PretrainNormalizer
from r1det.detection.offline.stage import OfflineStage
from r1det.detection.offline.weights import save_stage


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    """A random off-line stage in the shipped file format (the benchmarks' quick runs need no real one)."""
    torch.manual_seed(0)
    stage = OfflineStage(["a", "b", "c"])
    path = tmp_path_factory.mktemp("weights") / "offline_stage.pt"
    save_stage(path, stage, PretrainNormalizer.from_stats(torch.zeros(stage.feature_dim), 5.0), {"test": True})
    return path
