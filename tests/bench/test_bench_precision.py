"""``r1det bench precision``: every dtype timed on real rendered frames (random weights), and bad names refused."""

from __future__ import annotations

import json

import pytest

from r1det.bench.precision import main


def test_an_unknown_dtype_is_refused_before_any_rendering():
    with pytest.raises(ValueError, match="float16"):
        main(["--dtypes", "float32,float16"])


def test_times_each_part_in_each_dtype(weights, tmp_path):
    out = tmp_path / "precision.json"
    rc = main(["--dtypes", "float32,int8", "--objects", "1", "--frames", "4", "--classes", "3", "--centres", "20",
               "--weights", str(weights), "--threads", "1", "--json", str(out)])
    assert rc == 0
    r = json.loads(out.read_text())
    assert r["frames"] == 4 and r["classes"] == 3 and r["centres"] == 20
    assert set(r["times"]) == {"extractor float32", "extractor int8", "kernel float32", "kernel int8"}
    for part in r["times"].values():
        assert 0 < part["median_ms"] <= part["p90_ms"]
