"""``r1det bench selector``: a tiny run end to end (real simulator, on-line detector with a random off-line
stage, the selector's policy) that checks the JSON, the table and the PNG, not the scores."""
from __future__ import annotations

import json

import pytest

from r1det.bench.selector import CANDIDATES, SelectorBenchConfig, main, right_boxes, sweep


def test_tiny_run_writes_json_and_png(weights, tmp_path, capsys):
    out, png = tmp_path / "sel.json", tmp_path / "sel.png"
    assert main(["--quick", "--train-frames", "3", "--arrangements", "A", "--pitches", "27", "--yaws=-6,6",
                 "--weights", str(weights), "--json", str(out), "--png", str(png)]) == 0
    r = json.loads(out.read_text())
    assert len(r["views"]) == 2 and len(r["objects"]) == 4 and set(r["class_reports"]) == set(r["objects"])
    for v in r["views"]:
        assert v["arrangement"] == "A" and len(v["scores"]) == len(v["right"]) == len(v["labels"])
        assert all(s >= 0 for s in v["scores"])          # the detector keeps scores > 0 (rounded to 1e-4)
    assert len(r["sweep"]) == len(CANDIDATES)
    for row in r["sweep"]:
        assert row["ask"] + row["self"] + row["skip"] == pytest.approx(1.0)
    assert png.stat().st_size > 1000 and "th_min" in capsys.readouterr().out


def test_sweep_and_right_boxes_on_fixed_views():
    import numpy as np

    ok = right_boxes(np.array([[0, 0, 10, 10], [0, 0, 10, 10], [50, 50, 60, 60]], np.float32), ["a", "b", "a"],
                     np.array([[1, 1, 10, 10]], np.float32), ["a"])
    assert ok.tolist() == [True, False, False]
    views = [{"scores": [0.9, 0.8], "right": [True, False]}, {"scores": [], "right": []},
             {"scores": [0.35], "right": [True]}, {"scores": [0.05, 0.9], "right": [True, True]}]
    (row,) = sweep(views, [(0.1, 0.3, 0.4)])
    assert (row["self"], row["skip"], row["ask"], row["no_box"], row["low_box"]) == (0.25, 0.25, 0.5, 0.25, 0.25)
    assert row["box_precision"] == 0.5 and row["image_precision"] == 0.0


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="pitches"):
        SelectorBenchConfig(pitches_deg=(80.0,))           # below the neck's 50 degree limit
    with pytest.raises(ValueError, match="group"):
        SelectorBenchConfig(group=5)
