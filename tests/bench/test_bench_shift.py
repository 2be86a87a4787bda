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
                    "map_at_threshold": {"0": 0.1, "1": 0.3, "mean": 0.2}, "proposal_recall": 0.9}
            for k, (label, f) in enumerate(scenes())}
    text = format_table({"config": {"groups": groups}, "rows": rows})
    lines = text.splitlines()
    assert lines[0] == "| scene | group 0 | group 1 | mean | change | mean above threshold | proposal recall |"
    assert lines[2] == "| all factors | 0.200 | 0.400 | **0.300** |  | 0.200 | 0.900 |"
    assert lines[3] == "| without viewpoint | 0.300 | 0.400 | **0.350** | +0.050 | 0.200 | 0.900 |"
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


def test_groups_are_scored_ranking_every_detection_and_above_the_threshold():
    """A right detection scored below the detector's threshold counts in the ranked mAP, not in the other;
    each group is scored on its own frames and objects only."""
    import math
    import types

    import numpy as np
    import torch

    from r1det.bench.shift import _score_groups
    from r1det.detection.online.detector import DetectionResult
    from r1det.detection.pretrain.data import LabelledFrame

    box = np.array([[2, 2, 12, 12]], np.float32)
    frames = [LabelledFrame(np.full((24, 32, 3), k, np.uint8), box, [name], "A", g)
              for k, (name, g) in enumerate([("a", 0), ("a", 0), ("b", 1)])]
    scores = {0: 0.8, 1: -0.4, 2: 0.5}  # frame 1's right box scores below the threshold 0

    class Scripted:
        config = types.SimpleNamespace(score_threshold=0.0)

        def predict(self, image, score_threshold=None):
            assert score_threshold == -math.inf
            k = int(image[0, 0, 0])
            return DetectionResult(torch.from_numpy(box), torch.tensor([scores[k]]), [frames[k].labels[0]])

    ranked, cut = _score_groups(Scripted(), frames, {0: ["a"], 1: ["b"]})
    assert ranked == {"0": 1.0, "1": 1.0, "mean": 1.0}
    assert cut["1"] == 1.0 and cut["0"] == pytest.approx(6 / 11)  # VOC07 11-point AP at recall 1/2
    assert cut["mean"] == pytest.approx((1 + 6 / 11) / 2)
