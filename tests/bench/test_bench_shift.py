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
    rows = {label: {"factors": list(f), "views": 8, "map": {"0": 0.2 + 0.1 * k, "1": 0.4, "mean": 0.3 + 0.05 * k},
                    "proposal_recall": 0.9} for k, (label, f) in enumerate(scenes())}
    text = format_table({"config": {"groups": groups}, "rows": rows})
    lines = text.splitlines()
    assert lines[0] == "| scene | group 0 | group 1 | mean | change | proposal recall |"
    assert lines[2] == "| all factors | 0.200 | 0.400 | **0.300** |  | 0.900 |"
    assert lines[3] == "| without viewpoint | 0.300 | 0.400 | **0.350** | +0.050 | 0.900 |"
    assert len(lines) == 2 + len(rows)


def test_proposal_recall_counts_the_boxes_some_proposal_covers_at_iou_one_half():
    import numpy as np
    import torch

    from r1det.bench.shift import proposal_recall
    from r1det.detection.pretrain.data import LabelledFrame

    class Proposals:  # the extractor's contract: per image (proposals [R, 4], features [R, D])
        def __init__(self, props):
            self.props = props

        def extract(self, images, mode):
            assert mode == "test"
            return [(self.props[id(im)], torch.zeros(len(self.props[id(im)]), 4)) for im in images]

    a, b, empty = (np.zeros((24, 32, 3), np.uint8) for _ in range(3))
    frames = [LabelledFrame(a, np.array([[0, 0, 10, 10], [20, 0, 30, 10]], np.float32), ["x", "y"], "A", 0),
              LabelledFrame(b, np.array([[0, 0, 10, 10]], np.float32), ["x"], "A", 0),
              LabelledFrame(empty, np.zeros((0, 4), np.float32), [], "A", 0)]
    props = {id(a): torch.tensor([[0.0, 0.0, 10.0, 12.0], [20.0, 0.0, 24.0, 10.0]]),  # IoU 0.83 and 0.4
             id(b): torch.zeros((0, 4)), id(empty): torch.zeros((0, 4))}
    assert proposal_recall(Proposals(props), frames) == pytest.approx(1 / 3)
    assert np.isnan(proposal_recall(Proposals(props), frames[2:]))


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
