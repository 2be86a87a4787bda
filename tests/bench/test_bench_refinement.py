"""``r1det bench refinement``: its settings, the tour's other view poses, the report's tables."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from r1det.bench.refinement import GOALS, PAPER, VARIANTS, RefinementBenchConfig
from r1det.bench.refinement_loop import Wiring, perturbed
from r1det.bench.refinement_report import format_tables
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


def test_tracker_settings_come_from_the_command_line_and_bad_ones_are_refused(capsys):
    from r1det.bench.refinement_cli import main

    for bad, why in ((["--tracker", "bogus=1"], "unknown settings ['bogus']"),
                     (["--tracker", "unseen_score=high"], "unseen_score"),
                     (["--tracker", "check_unseen"], "key=value")):
        with pytest.raises(SystemExit) as exc:
            main(["--quick", *bad])
        assert exc.value.code == 2 and why in capsys.readouterr().err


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
    weak = {k: stat(v) for k, v in {"after_A": 0.9, "after_B": 0.8, "images": 150.0, "update_s": 2.0, "extract_s": 9.0,
                                     "manual_images": 3.0, "manual_boxes": 9.0, "al_images": 40.0,
                                     "al_boxes": 120.0, "ssl_images": 60.0, "tracker_map": 0.95,
                                     "pseudo_map": 0.9}.items()}
    seed = {"supervised": {"fit_s": {"mug_0": 0.5}},
            "groups": {str(g): {"objects": [f"mug_{g}"], "ap_before_A": {f"mug_{g}": 0.25},
                                "weak": {"ap_after_A": {f"mug_{g}": 0.75}}} for g in groups}}
    return {"config": {"groups": list(groups), "seeds": [0], "variants": ["weak"]}, "seeds": {"0": seed},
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


def test_the_map_at_the_detectors_threshold_is_tabled_beside_the_ranked_one_when_the_json_has_it():
    result = _result()
    assert "above the detector's threshold" not in format_tables(result)  # a JSON from before the ranking
    s = result["summary"]
    s["before_A_at_threshold"], s["before_B_at_threshold"] = {"mean": 0.41}, {"mean": 0.32}
    s["weak"]["after_A_at_threshold"], s["weak"]["after_B_at_threshold"] = {"mean": 0.85}, {"mean": 0.7}
    text = format_tables(result)
    assert "| no refinement | 41.0 | 32.0 |" in text and "| weak supervision (this system) | 85.0 | 70.0 |" in text


def test_the_tables_count_the_boxes_found_at_any_score_and_above_the_threshold_when_the_json_has_them():
    result = _result()
    assert "Of A's ground-truth boxes" not in format_tables(result)
    for g, (recall, found, cut) in zip(("0", "1"), ((0.9, [90, 100], [80, 100]), (0.8, [150, 200], [100, 200]))):
        grp = result["seeds"]["0"]["groups"][g]
        grp["proposal_recall_A"] = recall
        grp["weak"].update(boxes_found_A=found, boxes_found_A_at_threshold=cut)
    text = format_tables(result)
    assert "Of A's ground-truth boxes, 85.0 % have a test proposal" in text
    assert "| weak supervision (this system) | 80.0 | 60.0 |" in text  # 240 and 180 of 300


def test_the_tables_sum_the_trackers_hand_overs_by_cause_when_the_json_has_them():
    result = _result()
    assert "hand-overs" not in format_tables(result)  # a JSON from before the count
    for g, n in zip(("0", "1"), (2, 5)):
        result["seeds"]["0"]["groups"][g]["weak"]["handovers"] = {"no_tracks": 1, "track_failed": n, "unseen": 0}
    assert "by cause (all seeds and groups): no_tracks 2, track_failed 7, unseen 0." in format_tables(result)


def test_the_tables_sum_the_fates_of_the_trackers_boxes_when_the_json_has_them():
    result = _result()
    assert "against the truth" not in format_tables(result)
    for g, n in zip(("0", "1"), (3, 4)):
        result["seeds"]["0"]["groups"][g]["weak"]["tracker_errors"] = {"right": 10 * n, "grown": n, "missed": 1}
    result["seeds"]["0"]["groups"]["1"]["weak"]["tracker_errors"]["gone"] = 2  # a cause only one group has
    assert ("boxes against the truth (all seeds and groups; `label_errors`): right 70, grown 7, missed 2, gone 2."
            in format_tables(result))


def test_the_report_links_its_figures_and_says_which_goals_are_missed_by_how_much(tmp_path):
    from r1det.bench.detector_eval import Dets
    from r1det.bench.refinement_figures import Example, plot_examples, plot_groups, plot_manual
    from r1det.bench.refinement_report import NOTES, goal_rows, write_report

    result = _result(groups=(0, 1))
    result["summary"]["weak"]["after_A"]["mean"] = 0.85  # 5 points short of 90
    result.update(machine={"cpu_count": 2, "torch": "x", "torch_threads": 2, "python": "3",
                           "load_average_before": [1.0], "load_average_after": [2.0]}, total_s=600.0)
    rows = {r["measure"]: r for r in goal_rows(result)}
    assert not rows["after_A"]["ok"] and rows["after_A"]["short"] == pytest.approx(5.0)
    assert rows["before_A"]["ok"] and rows["before_A"]["short"] == 0.0
    img = np.zeros((40, 60, 3), np.uint8)
    none: Dets = (np.zeros((0, 4), np.float32), np.zeros(0, np.float32), [])
    one: Dets = (np.array([[5, 5, 30, 30]], np.float32), np.array([0.9], np.float32), ["mug_1"])
    figures = {k: tmp_path / "img" / f"paper_{k}.png" for k in ("groups", "manual", "examples")}
    plot_groups(result, figures["groups"])
    plot_manual(result, figures["manual"])
    plot_examples([Example(0, "A", img, none, one), Example(1, "B", img, one, one)], figures["examples"])
    grid = cv2.imread(str(figures["examples"]))
    assert grid.shape == (2 * (40 + 22 + 4), 4 * (60 + 4), 3)  # 2 groups x (A, B) x (before, after)
    assert all(p.stat().st_size > 1000 for p in figures.values())
    write_report(result, tmp_path / "paper.md", "r1det bench refinement --quick", figures)
    text = (tmp_path / "paper.md").read_text()
    assert "    r1det bench refinement --quick" in text and "](img/paper_examples.png)" in text
    assert "**Goals missed**: after_A by 5.0." in text and "| after_A | 88.9 | >= 90.0 | 85.0 | miss |" in text
    assert "| group | object | before | weak |" in text and "| 2 | mug_1 | 25.0 | 75.0 |" in text
    assert not list(tmp_path.glob("*.tmp")) and not list((tmp_path / "img").glob("*.tmp.png"))
    assert "seeds at once" not in text and NOTES not in text


def test_a_report_written_again_keeps_its_notes_and_says_when_seeds_ran_at_once(tmp_path):
    from r1det.bench.refinement_report import NOTES, write_report

    result = _result(groups=(0, 1))
    result.update(machine={"cpu_count": 2, "torch": "x", "torch_threads": 1, "python": "3", "jobs": 3,
                           "load_average_before": [1.0], "load_average_after": [3.0]}, total_s=600.0)
    path = tmp_path / "paper.md"
    path.write_text(f"# an older report\n\n| old table |\n\n{NOTES}\n\n## Why B is low\n\nwallet_11 turned over.\n")
    write_report(result, path, "r1det bench refinement --jobs 3", {})
    text = path.read_text()
    assert "old table" not in text and "    r1det bench refinement --jobs 3" in text
    assert text.count(NOTES) == 1 and text.rstrip().endswith("## Why B is low\n\nwallet_11 turned over.")
    assert text.index("**Table I") < text.index(NOTES)
    assert "3 seeds at once in as many processes" in text
    write_report(result, path, "r1det bench refinement --jobs 3", {})
    assert path.read_text() == text  # written again: the same page, the notes once


def test_the_example_frame_is_the_busiest_and_shows_only_the_groups_objects():
    from r1det.bench.refinement_figures import example, pick_frame
    from r1det.detection.pretrain.data import LabelledFrame

    img = np.zeros((8, 8, 3), np.uint8)
    frames = [LabelledFrame(img, np.zeros((k, 4), np.float32), ["a"] * k, "A", 0) for k in (1, 3, 3, 2)]
    assert pick_frame(frames) == 1 and pick_frame([]) == -1
    dets = [(np.ones((2, 4), np.float32), np.array([0.9, 0.8], np.float32), ["a", "other"])] * 4
    ex = example(0, "A", frames, dets, dets, ["a"])
    assert ex is not None and ex.before[2] == ["a"] and ex.after[1].tolist() == pytest.approx([0.9])
    assert example(0, "A", [], [], [], ["a"]) is None


@pytest.fixture(scope="module")
def taught():
    """A simulator and a detector taught group 0's objects in hand (ground-truth boxes, 6 frames each)."""
    from r1det.detection.offline.extractor import FeatureExtractor
    from r1det.detection.online.detector import OnlineDetector
    from r1det.sim import SimConfig, Simulator

    sim = Simulator(SimConfig(width=320, height=240))
    detector = OnlineDetector(FeatureExtractor.from_weights(None))
    for inst in sim.catalog.groups[0]:
        sim.scene_handheld(inst.name, "mixed", seed=1)
        pairs = []
        while len(pairs) < 6:
            for _ in range(5):
                sim.step()
            cam = sim.render(("head",)).cameras["head"]
            pairs += [(cam.rgb, np.array(g.box, np.float32)) for g in cam.gt if g.label == inst.name]
        detector.train(inst.name, pairs)
    yield sim, detector
    sim.close()


def _short_tour():
    import dataclasses

    traj = load_trajectory()
    steps = tuple(dataclasses.replace(s, dwell=1.0) for s in traj.steps[:2])
    return dataclasses.replace(traj, steps=steps, frames=4)


def test_an_exploration_answers_each_ask_by_tracker_or_teacher_and_pauses_for_the_teacher(taught):
    from r1det.bench.refinement_loop import explore

    sim, detector = taught
    exp = explore(sim, detector, _short_tour(), 0, "A", Wiring())
    c = exp.counts
    names = {i.name for i in sim.catalog.groups[0]}
    assert c["explorer"]["state"] == "finished" and c["cut"] == 0
    assert c["scored"] == len(exp.frames) == len(exp.seqs) == len(exp.dets) >= 8
    assert all(set(f.labels) <= names for f in exp.frames)  # distractors have no box
    sel, trk, tea = c["selector"], c["tracker"], c["teacher"]
    assert sel["seen"] == c["scored"] and sel["asked"]["total"] > 0
    assert trk["asks"] == sel["asked"]["total"]
    assert tea["images_annotated"] == trk["sent_to_human"] >= 1  # every ask that reached the human was answered
    assert c["controls"]["pause"] == c["controls"]["resume"] >= 1
    by = exp.by_annotator()
    assert set(by) <= {"self", "tracker", "teacher"} and by.get("teacher", 0) >= 1
    assert set(exp.labelled) <= set(exp.seqs)
    for lab in exp.labelled.values():
        assert lab.image.shape == (240, 320, 3) and len(lab.boxes) == len(lab.labels)
    assert len(exp.samples()) == len(exp.labelled)
    assert exp.annotators() == [lab.annotator for lab in exp.labelled.values()]  # aligned with samples()
    assert sum(who == "self" for who in exp.annotators()) == by.get("self", 0)


def test_active_learning_alone_sends_every_ask_to_the_teacher_and_a_tour_only_scores(taught):
    from r1det.bench.refinement_loop import explore

    sim, detector = taught
    al = explore(sim, detector, _short_tour(), 0, "A", Wiring(self_labels=False, asks="human"))
    assert al.counts["teacher"]["images_annotated"] == al.counts["selector"]["asked"]["total"] > 0
    assert al.counts["tracker"]["asks"] == 0 and set(al.by_annotator()) == {"teacher"}
    tour = explore(sim, detector, _short_tour(), 0, "B", record_only=True)
    assert tour.frames and not tour.labelled and tour.counts["selector"]["seen"] == 0


def test_the_live_run_gets_the_demo_manifest_with_the_seed_and_compares_table_one():
    from r1det.bench.refinement_live import agreement, with_seed
    from r1det.launcher import load_manifest

    demo = load_manifest("demo")
    seeded = with_seed(demo, 2)
    sim = next(m for m in seeded.modules if m.kind == "sim")
    assert sim.config["seed"] == 2 and sim.config["catalog_seed"] == 2
    assert [m.name for m in seeded.modules] == [m.name for m in demo.modules]
    assert seeded.connections == demo.connections
    live = {"0": {"groups": {"1": {"before_A": 0.4, "after_A": 0.85}, "2": {"error": "did not end"}}}}
    ref = {"0": {"groups": {"1": {"before_A": 0.5, "weak": {"after_A": 0.9}}}}}
    [row] = agreement(live, ref)
    assert row["group"] == "1" and row["d_before"] == pytest.approx(-0.1) and row["d_after"] == pytest.approx(-0.05)
    # the bus carries the detections above the threshold: a ranked in-process run is compared at it
    ref["0"]["groups"]["1"].update(before_A=0.6, before_A_at_threshold=0.45)
    ref["0"]["groups"]["1"]["weak"].update(after_A=0.95, after_A_at_threshold=0.8)
    [row] = agreement(live, ref)
    assert row["before"] == 0.45 and row["d_after"] == pytest.approx(0.05)


def test_the_pose_table_splits_b_by_whether_a_showed_the_pose():
    from r1det.bench.refinement_report import pose_table

    result = _result(groups=(0, 1))
    assert pose_table(result) == ""  # results made before poses were kept
    for g, (pose_b, ap) in enumerate([("side", 0.2), ("upright", 0.8)]):
        grp = result["seeds"]["0"]["groups"][str(g)]
        grp.update(poses_A={f"mug_{g}": "upright"}, poses_B={f"mug_{g}": pose_b}, ap_before_B={f"mug_{g}": 0.1})
        grp["weak"]["ap_after_B"] = {f"mug_{g}": ap}
    text = pose_table(result)
    assert "| 0 | 1 | mug_0 | upright | side | 10.0 | 20.0 |" in text
    assert "did not show: 20.0 % over 1; in the pose they had on A: 80.0 % over 1." in text
