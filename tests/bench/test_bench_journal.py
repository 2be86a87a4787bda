"""``r1det bench journal`` on a few annotations: every record timed and read back."""
from __future__ import annotations

import json

import pytest

from r1det.bench.journal import main, run


def test_appends_are_timed_and_read_back(tmp_path, capsys):
    res = run(n=12, width=64, height=48, boxes=2, folder=tmp_path)
    assert res["n"] == 12 and res["record_bytes"] > 64 * 48 * 3  # the frame's bytes and a header
    ap = res["append_ms"]
    assert 0 < ap["p50"] <= ap["p99"] <= ap["max"]
    assert list(tmp_path.iterdir()) == []  # the journal is removed
    out = tmp_path / "r.json"
    assert main(["--n", "3", "--width", "32", "--height", "24", "--dir", str(tmp_path), "--json", str(out)]) == 0
    assert json.loads(out.read_text())["n"] == 3 and "append (write + fsync)" in capsys.readouterr().out


def test_bad_settings_are_refused(tmp_path):
    with pytest.raises(ValueError, match="at least 1"):
        run(n=0, folder=tmp_path)
    with pytest.raises(SystemExit):
        main(["--n", "2", "--dir", str(tmp_path / "missing")])
