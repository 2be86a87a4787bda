"""``r1det bench shift``: its rows, its table and its settings (the run itself is a benchmark, not a test)."""
from __future__ import annotations

import pytest

from r1det.bench.shift import SCENES, ShiftBenchConfig, format_table, scenes
from r1det.sim.shift import SHIFT_FACTORS


def test_rows_turn_each_factor_off_once():
    rows = scenes()
    assert rows[0] == ("all factors", SHIFT_FACTORS) and rows[-1] == ("plain table (none)", ())
    n = len(SHIFT_FACTORS)
    for (label, factors), off in zip(rows[1:1 + n], SHIFT_FACTORS):
        assert label == f"without {off}" and set(factors) == set(SHIFT_FACTORS) - {off}
    assert rows[1 + n:-1] == [(f"{f} only", (f,)) for f in SHIFT_FACTORS]
    assert SCENES == [label for label, _ in rows]


def test_table_gives_each_row_its_groups_mean_and_change():
    groups = {"0": ["a_0"], "1": ["b_0"]}
    rows = {label: {"factors": list(f), "views": 8, "map": {"0": 0.2 + 0.1 * k, "1": 0.4, "mean": 0.3 + 0.05 * k}}
            for k, (label, f) in enumerate(scenes())}
    text = format_table({"config": {"groups": groups}, "rows": rows})
    lines = text.splitlines()
    assert lines[0] == "| scene | group 0 | group 1 | mean | change |"
    assert lines[2] == "| all factors | 0.200 | 0.400 | **0.300** |  |"
    assert lines[3] == "| without viewpoint | 0.300 | 0.400 | **0.350** | +0.050 |"
    assert len(lines) == 2 + len(rows)


def test_settings_are_checked():
    assert ShiftBenchConfig.quick().train_frames == 40 and ShiftBenchConfig().train_frames == 150
    with pytest.raises(ValueError, match="arrangement"):
        ShiftBenchConfig(arrangement="C")
    with pytest.raises(ValueError):
        ShiftBenchConfig(views=0)


def test_rows_are_picked_by_short_name_with_all_factors_always_first():
    from r1det.bench.shift import SCENES, chosen_scenes, row_key

    keys = [row_key(label) for label in SCENES]
    assert keys[0] == "all" and keys[-1] == "none" and "-poses" in keys and "poses" in keys
    assert len(set(keys)) == len(keys)
    assert [label for label, _ in chosen_scenes(("none", "-room"))] == [SCENES[0], "without room", SCENES[-1]]
    assert [f for _, f in chosen_scenes(("camera",))][1] == ("camera",)
    assert len(chosen_scenes(())) == len(SCENES)
    with pytest.raises(ValueError, match="unknown row"):
        ShiftBenchConfig(rows=("-weather",))
