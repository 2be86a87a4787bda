"""``r1det bench ablation``: a tiny grid end to end (real simulator and extractor, random weights), and the
dotted paths of ``--vary``."""

from __future__ import annotations

import json

import pytest

from r1det.bench.detector_ablation import main, replace_path
from r1det.config import SettingError
from r1det.detection.online.config import OnlineDetectorConfig


def test_replace_path_sets_a_nested_field_and_checks_it():
    cfg = replace_path(OnlineDetectorConfig(), "minibootstrap.falkon.sigma", 5)
    assert cfg.minibootstrap.falkon.sigma == 5.0 and isinstance(cfg.minibootstrap.falkon.sigma, float)
    assert cfg.minibootstrap.falkon.penalty == OnlineDetectorConfig().minibootstrap.falkon.penalty
    assert replace_path(cfg, "score_threshold", 0.2).score_threshold == 0.2
    with pytest.raises(SettingError, match="unknown parameter 'sigmaa'"):
        replace_path(cfg, "minibootstrap.falkon.sigmaa", 5)
    with pytest.raises(ValueError, match="not a settings table"):
        replace_path(cfg, "score_threshold.x", 5)
    with pytest.raises(SettingError, match="sigma"):
        replace_path(cfg, "minibootstrap.falkon.sigma", -1.0)


def test_a_bad_vary_is_refused_before_any_rendering(capsys):
    with pytest.raises(SystemExit):
        main(["--vary", "minibootstrap.falkon.sigma"])
    assert "PATH=V1,V2" in capsys.readouterr().err


def test_tiny_grid_writes_a_row_per_combination(weights, tmp_path):
    out = tmp_path / "ablation.json"
    rc = main(["--seed", "7", "--objects", "2", "--train-frames", "4", "--heldout-frames", "2", "--proposals", "50",
               "--vary", "minibootstrap.falkon.sigma=5,15", "--vary", "minibootstrap.falkon.penalty=1e-3,1e-4",
               "--head", "float32,int8", "--weights", str(weights), "--threads", "1", "--json", str(out)])
    assert rc == 0
    r = json.loads(out.read_text())
    assert r["seed"] == 7 and r["train_frames"] == 8 and r["heldout_frames"] == 4
    assert r["varied"] == ["minibootstrap.falkon.sigma", "minibootstrap.falkon.penalty"]
    combos = [(row["head"], row["minibootstrap.falkon.sigma"], row["minibootstrap.falkon.penalty"])
              for row in r["rows"]]
    assert sorted(combos) == sorted((h, s, p) for h in ("float32", "int8") for s in (5, 15) for p in (1e-3, 1e-4))
    for row in r["rows"]:
        assert 0.0 <= row["handheld_map"] <= 1.0 and 0.0 <= row["table_map"] <= 1.0
        assert row["add_class_median_s"] > 0 and row["proposals"] == 50
