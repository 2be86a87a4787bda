"""``r1det bench tracker``: a tiny run end to end (real simulator, real OpenCV trackers, the real annotation
tracker asked about every frame); it checks the JSON's fields and that the values are sane, and the
default-picking rule on fixed rows."""
from __future__ import annotations

import json

import pytest

from r1det.bench.tracker import TABLE_VIEWS, TrackerBenchConfig, main, pick_default


def test_tiny_run_writes_every_field(tmp_path, capsys):
    out, png = tmp_path / "tracker.json", tmp_path / "tracker.png"
    assert main(["--groups", "4", "--frames-per-view", "3", "--algorithms", "medianflow,kcf",
                 "--json", str(out), "--png", str(png)]) == 0
    r = json.loads(out.read_text())
    assert [row["algorithm"] for row in r["rows"]] == ["medianflow", "kcf"] and png.stat().st_size > 0
    assert r["views"] == list(TABLE_VIEWS) and r["gt_objects_mean"] > 0
    for row in r["rows"]:
        assert row["frames"] == 4 * 3 and row["answered"] + row["asks"] == row["frames"]
        assert row["asks_per_100_by_cause"]["no_tracks"] > 0  # frame 0: nothing to propagate yet
        assert row["map"] is None or 0.0 <= row["map"] <= 1.0
        assert row["fps"] > 0 and 0 < row["mean_objects"] <= 5
    assert r["default"] in ("medianflow", "kcf")
    assert "| medianflow |" in capsys.readouterr().out


def test_the_default_is_the_fewest_asks_among_fast_and_accurate_trackers():
    def row(name, m, fps, asks):
        return {"algorithm": name, "map": m, "fps": fps, "asks_per_100": asks}
    rows = [row("slow_best", 0.99, 2.0, 1.0), row("fast_bad", 0.60, 90.0, 1.0),
            row("fast_good", 0.95, 40.0, 6.0), row("fast_good_fewer", 0.92, 20.0, 3.0)]
    assert pick_default(rows) == "fast_good_fewer"
    assert pick_default([row("only_slow", 0.5, 1.0, 9.0)]) == "only_slow"


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="groups"):
        TrackerBenchConfig(groups=(7,))
    with pytest.raises(ValueError, match="views"):
        TrackerBenchConfig(views=0)
    assert TrackerBenchConfig.quick().groups == (0, 4)
