"""``r1det bench tracker``: a tiny run end to end (real simulator, real OpenCV trackers, the real annotation
tracker asked about every frame); it checks the JSON's fields and that the values are sane, and the
default-picking rule on fixed rows."""
from __future__ import annotations

import json

import pytest

from r1det.bench.tracker import TABLE_VIEWS, TrackerBenchConfig, label_yield, main, pick_default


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


def test_the_default_labels_most_frames_right_among_fast_trackers():
    def row(name, m, prop, fps, asks):
        return {"algorithm": name, "map": m, "propagated_frac": prop, "fps": fps, "asks_per_100": asks}
    rows = [row("slow_best", 0.99, 0.99, 2.0, 1.0),          # too slow for the stream
            row("drifts", 0.60, 0.99, 90.0, 1.0),            # never gives up, wrong boxes: yield 0.59
            row("gives_up", 0.98, 0.68, 160.0, 31.5),        # exact, but a human for a third of the frames: 0.67
            row("balanced", 0.91, 0.97, 260.0, 3.0)]         # 0.88
    assert pick_default(rows) == "balanced"
    assert label_yield(rows[3]) == pytest.approx(0.91 * 0.97)
    assert pick_default([row("only_slow", 0.5, 0.9, 1.0, 9.0)]) == "only_slow"
    ties = [row("more_asks", 0.9, 1.0, 50.0, 5.0), row("fewer_asks", 0.9, 1.0, 20.0, 2.0)]
    assert pick_default(ties) == "fewer_asks"


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="groups"):
        TrackerBenchConfig(groups=(7,))
    with pytest.raises(ValueError, match="views"):
        TrackerBenchConfig(views=0)
    assert TrackerBenchConfig.quick().groups == (0, 4)
