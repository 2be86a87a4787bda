"""``r1det bench exploration`` on one group and a two-step trajectory: the table, the JSON and the sheet."""
from __future__ import annotations

import json

import cv2

from r1det.bench.exploration import main

SHORT = """
[[steps]]
name = "centre"
dwell = 0.2
[steps.joints]
neck_pitch = 33.0
[[steps]]
name = "left"
dwell = 0.2
[steps.joints]
torso_yaw = 20.0
neck_yaw = -22.0
"""


def test_bench_walks_both_arrangements_and_counts_the_visible_objects(tmp_path, capsys):
    traj = tmp_path / "t.toml"
    traj.write_text(SHORT)
    out, sheet = tmp_path / "r.json", tmp_path / "sheet.png"
    assert main(["--trajectory", str(traj), "--groups", "2", "--sheet-group", "2",
                 "--sheet", str(sheet), "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["steps"] == ["centre", "left"]
    assert [(r["group"], r["arrangement"]) for r in data["results"]] == [(2, "A"), (2, "B")]
    for r in data["results"]:
        assert r["state"] == "finished" and len(r["reach_s"]) == 2 and all(t > 0 for t in r["reach_s"])
        assert r["visible"] == [4, 4] and all(0 <= f <= v for f, v in zip(r["in_frame"], r["visible"]))
        assert r["duration_s"] >= sum(r["reach_s"]) + 0.4
    img = cv2.imread(str(sheet))
    assert img.shape == (2 * (240 + 22), 2 * 320, 3)  # a row per arrangement, a column per step
    assert "2A" in capsys.readouterr().out
