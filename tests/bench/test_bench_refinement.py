"""``r1det bench refinement``: its settings, the tour's other view poses, the report's tables."""
from __future__ import annotations

import numpy as np
import pytest

from r1det.bench.refinement import GOALS, PAPER, VARIANTS, RefinementBenchConfig, format_tables
from r1det.bench.refinement_loop import Wiring, perturbed
from r1det.refinement.exploration import load_trajectory
from r1det.robot import JOINT


def test_settings_are_checked():
    assert RefinementBenchConfig().seeds == (0, 1, 2) and RefinementBenchConfig.quick().seeds == (0,)
    for bad in ({"groups": (5,)}, {"seeds": ()}, {"variants": ("full",)}, {"variants": ("weak", "magic")},
                {"train_frames": 0}):
        with pytest.raises(ValueError):
            RefinementBenchConfig(**bad)
    with pytest.raises(ValueError, match="asks"):
        Wiring(asks="robot")


def test_the_tour_moves_every_pose_a_little_within_the_limits():
    traj = load_trajectory()
    tour = perturbed(traj, np.random.default_rng(0), degrees=6.0, heave_m=0.04)
    assert [s.name for s in tour.steps] == [s.name for s in traj.steps]
    moved = 0
    for a, b in zip(traj.steps, tour.steps):
        assert a.joints.keys() == b.joints.keys() and a.dwell == b.dwell
        for j, v in a.joints.items():
            lo, hi = JOINT[j].limits
            assert lo <= b.joints[j] <= hi
            assert abs(b.joints[j] - v) <= (0.04 if j == "torso_heave" else np.radians(6.0)) + 1e-9
            moved += b.joints[j] != v
    assert moved >= len(traj.steps)
    again = perturbed(traj, np.random.default_rng(0))
    assert again.steps == tour.steps  # seeded


def _result(groups=(0, 1)):
    per = [0.5, 0.7]
    stat = lambda v: {"mean": v, "seed_std": 0.01, "per_group": [v] * len(groups)}  # noqa: E731
    weak = {k: stat(v) for k, v in {"after_A": 0.9, "after_B": 0.8, "images": 150.0, "update_s": 2.0,
                                     "manual_images": 3.0, "manual_boxes": 9.0, "al_images": 40.0,
                                     "al_boxes": 120.0, "ssl_images": 60.0, "tracker_map": 0.95,
                                     "pseudo_map": 0.9}.items()}
    return {"config": {"groups": list(groups), "seeds": [0], "variants": ["weak"]},
            "summary": {"before_A": {"mean": 0.6, "seed_std": 0.0, "per_group": per},
                        "before_B": {"mean": 0.5, "seed_std": 0.0, "per_group": per}, "weak": weak}}


def test_tables_put_the_papers_numbers_beside_ours_and_judge_the_goals():
    text = format_tables(_result())
    assert "| 1 | 50.0 (14.2) | 90.0 (78.3) | 3.0 / 9.0 (5 / 13) |" in text
    assert "| 2 | 70.0 (45.1) | 80.0 (78.2) |" in text  # Table III row of group 2
    goals = [line for line in text.splitlines() if line.startswith("| ") and line.split(" | ")[0][2:] in GOALS]
    assert len(goals) == len(GOALS)
    assert "| before_A | 40.3 | <= 60.0 | 60.0 | pass |" in text
    assert "| after_B | 69.9 | >= 80.0 | 80.0 | pass |" in text
    assert "| manual_images | 4.0 | <= 3 | 3.00 | pass |" in text
    assert set(VARIANTS) >= {"weak", "full"} and len(PAPER["after_A"]) == 5
