import json

import cv2

from r1det.bench.sim import main as bench_main
from r1det.sim.commands import catalog_main, snapshot_main


def test_catalog_json(capsys):
    assert catalog_main(["--seed", "3", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) >= 121
    test = [r for r in rows if r["split"] == "test"]
    assert sorted({r["group"] for r in test}) == [0, 1, 2, 3, 4] and len(test) == 21
    assert {"name", "category", "split", "group"} <= set(rows[0])


def test_catalog_table(capsys):
    assert catalog_main(["--split", "test"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split()[:4] == ["name", "category", "split", "group"]
    assert len(out) == 1 + 21 + 1


def test_snapshot_writes_png(tmp_path, capsys):
    out = tmp_path / "snap.png"
    assert snapshot_main(["--scene", "table:3:B", "--out", str(out), "--width", "160", "--height", "120"]) == 0
    img = cv2.imread(str(out))
    assert img.shape == (22 + 2 * (120 + 22), 2 * 160, 3)
    assert snapshot_main(["--scene", "handheld:nothing_0", "--out", str(out)]) == 2
    assert "unknown object" in capsys.readouterr().err


def test_bench_writes_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert bench_main(["--frames", "3", "--sizes", "64x48", "--json", str(out)]) == 0
    res = json.loads(out.read_text())["results"]
    assert {(r["scenario"], r["width"]) for r in res} == {("handheld", 64), ("table", 64)}
    assert all(r["fps_render"] > 0 for r in res)
    assert "render fps" in capsys.readouterr().out
