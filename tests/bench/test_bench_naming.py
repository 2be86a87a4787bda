"""``r1det bench naming --quick``: a tiny run end to end (real simulator, blobber, collector, detector and
the manager's answering rule) with a random off-line stage saved like the shipped file, so the test does
not depend on ``models/``; it checks the JSON's fields and that the values are sane, not the accuracy."""
from __future__ import annotations

import json

import pytest

from r1det.bench.naming import NamingBenchConfig, main


def test_quick_run_writes_every_field(weights, tmp_path, capsys):
    out = tmp_path / "naming.json"
    assert main(["--quick", "--objects", "2", "--train-frames", "4", "--weights", str(weights),
                 "--set", "train_stride=2", "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    assert len(r["objects"]) == 2
    assert r["service_config"]["train_stride"] == 2 and r["config"]["train_frames"] == 4
    assert r["config"]["rule"] == "blob"  # the manager's rule: the detection on the blob
    for name in r["objects"]:
        t, n = r["per_object"][name]["teach"], r["per_object"][name]["name"]
        assert t["learned"] and t["samples"] == 4 and len(t["ious"]) == 4
        assert t["frames_rendered"] >= 7  # one box in two frames: 4 samples span at least 7 frames
        assert all(0.0 <= v <= 1.0 for v in t["ious"]) and 0.0 <= t["iou0.7_frac"] <= 1.0
        # questions at 2, 3, 4 s (the last frame scored is at 4.93 s)
        assert 0.0 <= n["accuracy"] <= 1.0 and len(n["e2e_answers"]) == 3
        assert len(n["answers"]) == len(n["frame_labels"]) - 14  # answers from the 2nd second on
    tot = r["total"]
    assert tot["learned"] == 2 and 0 <= tot["e2e_named"] <= 2 and 0.0 <= tot["accuracy"] <= 1.0
    printed = capsys.readouterr().out
    assert "naming accuracy" in printed and r["objects"][0] in printed


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="n_objects"):
        NamingBenchConfig(n_objects=0)
    with pytest.raises(ValueError, match="boxes"):
        NamingBenchConfig(boxes="none")
    with pytest.raises(ValueError, match="rule"):
        NamingBenchConfig(rule="nearest")
    assert NamingBenchConfig.quick().n_objects == 3
