"""``r1det bench detector``: a tiny run end to end (real simulator, real extractor, real baseline) and its parts.

The end-to-end run uses an off-line stage with random weights saved like the shipped file, so the test
does not depend on ``models/``; it checks the JSON's fields and that every value is sane, not speed.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from r1det.bench.detector import DetectorBenchConfig, _config, _parser, main
from r1det.bench.detector_baseline import (
    TARGET_REACHED,
    BaselineConfig,
    CurvePoint,
    PartlyTrainableTrunk,
    last_miss,
    time_to_reach,
)
from r1det.bench.detector_cache import CachedExtractor
from r1det.bench.detector_data import HandheldSpec, frames_per_motion
from r1det.bench.detector_eval import above, found_boxes, keep_labels, label_errors, score, top1_breakdown
from r1det.bench.detector_report import map_gap_target, speedup_verdict
from r1det.detection.offline.extractor import FeatureExtractor
from r1det.detection.pretrain.data import LabelledFrame, synthetic_frames

torch.set_num_threads(2)


@pytest.fixture(scope="module")
def extractor(weights):
    return FeatureExtractor.from_weights(weights)


# ----------------------------------------------------------------------------------------------- end to end
def test_tiny_run_writes_every_field_with_sane_values(weights, tmp_path, capsys):
    out = tmp_path / "bench.json"
    rc = main(["--objects", "2", "--train-frames", "5", "--heldout-frames", "3", "--table-frames", "1",
               "--fps-frames", "3", "--baseline-minutes", "1", "--baseline-epochs", "1", "--baseline-evals", "0",
               "--weights", str(weights), "--json", str(out)])
    assert rc == 0
    r = json.loads(out.read_text())
    for key in ("benchmark", "quick", "config", "machine", "frames", "timing", "online", "inference", "baseline",
                "speedup", "targets", "plot"):
        assert key in r, key
    names = r["config"]["objects"]
    assert len(names) == 2 and r["config"]["groups"] == [0]
    assert r["frames"] == {"train": 10, "heldout": 6, "table": 2, "train_per_object": 5, "heldout_per_object": 3}

    t = r["timing"]
    for key in ("render_s", "extract_train_s", "extract_train_per_frame_s", "extract_eval_s", "add_class_median_s",
                "add_class_total_s", "train_all_s", "total_s"):
        assert t[key] > 0, key
    assert set(t["add_class_s"]) == set(names)
    assert min(t["add_class_s"].values()) <= t["add_class_median_s"] <= max(t["add_class_s"].values())
    assert t["cache_misses_while_training"] == 0  # the timed training never ran the extractor

    on = r["online"]
    for key in ("handheld_map", "handheld_map_incremental", "table_map", "table_map_A", "table_map_B",
                "handheld_map_all_scores", "table_map_all_scores"):
        assert 0.0 <= on[key] <= 1.0, key
    assert set(on["handheld_ap"]) == set(names)
    assert all(0.0 <= v <= 1.0 for v in [*on["handheld_ap"].values(), *on["table_ap"].values()])
    assert set(on["table_ap"]) <= set(names)
    assert set(on["table_map_per_group"]["0"]) == {"A", "B"}
    assert set(on["handheld_top1"]) == {"correct", "right_label_bad_box", "wrong_label", "no_detection"}
    assert sum(on["handheld_top1"].values()) == pytest.approx(1.0)
    assert set(on["class_reports"]) == set(names)
    per_box = r["config"]["online_detector"]["minibootstrap"]["positives_per_box"]
    # 5 GT boxes per class, and up to per_box proposals on each
    assert all(5 <= rep["n_positives"] <= 5 * (1 + per_box) and rep["n_negatives"] > 0
               for rep in on["class_reports"].values())

    inf = r["inference"]
    assert inf["fps"] > 0 and inf["frames"] == 3
    assert 0 < inf["frame_ms_median"] <= inf["frame_ms_p90"]
    assert 0 < 1000 * inf["extract_s_per_frame"] and inf["classify_nms_refine_s_per_frame"] >= 0
    b = r["baseline"]
    curve = b["curve"]
    assert curve and all(0.0 <= p["map"] <= 1.0 for p in curve)
    assert [p["iterations"] for p in curve] == sorted(p["iterations"] for p in curve)
    assert curve[-1]["epoch"] == pytest.approx(1.0) and curve[-1]["iterations"] == 3  # 10 frames, batches of 4
    assert b["stopped_because"] == "max epochs"  # the whole budget (here the epoch cap), not FALKON's mAP
    assert b["best_map"] == max(p["map"] for p in curve)
    assert 0 < b["trainable_parameters"] < b["total_parameters"]

    sp = r["speedup"]
    assert sp["falkon_s"] == t["train_all_s"]
    assert sp["falkon_with_extraction_s"] == pytest.approx(t["train_all_s"] + t["extract_train_s"])
    if b["time_to_reach_falkon_map_s"] is None:
        assert sp["is_lower_bound"]
        assert sp["ratio"] == pytest.approx(max(b["budget_s"], b["last_miss_s"]) / sp["falkon_s"])
    else:
        assert not sp["is_lower_bound"]
        assert sp["ratio"] == pytest.approx(b["time_to_reach_falkon_map_s"] / sp["falkon_s"])
        assert sp["ratio_low"] == pytest.approx(b["last_miss_s"] / sp["falkon_s"]) and sp["ratio_low"] <= sp["ratio"]
    assert set(r["targets"]) == {"add_class_s", "handheld_map", "fps", "speedup", "map_gap"}
    assert r["targets"]["map_gap"]["value"] == pytest.approx(b["best_map"] - on["handheld_map"])
    assert all(isinstance(v["pass"], bool) for v in r["targets"].values())

    with open(r["plot"], "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
    printed = capsys.readouterr().out
    assert "pass/fail" in printed and "add one class" in printed and "speed-up baseline / FALKON" in printed
    assert "FALKON's mAP below it" in printed


# ----------------------------------------------------------------------------------------------- parts
def test_cached_extractor_answers_only_identical_requests(extractor):
    images = [f.image for f in synthetic_frames(2, seed=3)]
    boxes = [torch.tensor([[10.0, 20.0, 60.0, 90.0]]), torch.zeros(0, 4)]  # the second: no boxes at all
    cache = CachedExtractor(extractor)
    assert cache.precompute(images, "train", boxes, batch_size=1, desc="test") > 0
    first = cache.extract(images, "train", boxes)
    assert cache.hits == 2 and cache.misses == 0
    assert first[0][0].shape[0] >= 1 and torch.equal(first[0][0][0], boxes[0][0])  # GT box first, unchanged
    assert first[1][0].shape[0] == first[1][1].shape[0]  # empty boxes: proposals only
    assert first[0][1].dtype == torch.float16 and first[0][1].shape[1] == extractor.feature_dim
    again = cache.extract(images, "train", boxes)
    assert again[0][1] is first[0][1]  # the stored tensor itself: nothing recomputed
    cache.extract([images[0]], "train", [torch.tensor([[0.0, 0.0, 30.0, 30.0]])])  # other boxes
    cache.extract([images[1]], "test")  # other mode
    cache.extract([images[1].copy()], "train", [boxes[1]])  # equal pixels, another array
    assert cache.misses == 3
    with pytest.raises(ValueError, match="box sets"):
        cache.extract(images, "train", boxes[:1])


def _frame(boxes, labels) -> LabelledFrame:
    return LabelledFrame(np.zeros((240, 320, 3), np.uint8), np.asarray(boxes, np.float32).reshape(-1, 4), labels, "t")


def test_label_errors_tell_each_annotated_box_its_fate_against_the_truth():
    a, b, c, edge = [10, 10, 60, 60], [100, 100, 160, 150], [200, 20, 260, 90], [280, 100, 320, 160]
    frames = [_frame([a, b, c], ["a", "b", "c"]), _frame([edge, a], ["e", "a"]), _frame([b], ["b"])]
    annotations = [
        (np.array([[12, 10, 60, 62], [90, 90, 190, 180], [225, 20, 285, 90]], np.float32), ["a", "b", "c"]),
        (np.array([[290, 120, 300, 130]], np.float32), ["e"]),  # a's box is missed, e's shrunk
        (np.array([b, a], np.float32), ["b", "gone"]),  # "gone" is not on the frame
    ]
    fates = label_errors(annotations, frames, ["a", "b", "c", "e", "gone"])
    # a right; b 3 times its truth: grown; c shifted (IoU 0.41, same size); e shrunk at the border; a missed
    assert fates == {"right": 2, "grown": 1, "shrunk": 1, "shifted": 1, "gone": 1, "missed": 1, "at_border": 1}
    assert label_errors(annotations, frames, ["a"]) == {"right": 1, "grown": 0, "shrunk": 0, "shifted": 0,
                                                        "gone": 0, "missed": 1, "at_border": 0}


def test_keep_labels_filters_and_handles_no_detections():
    empty = keep_labels((np.zeros((0, 4)), np.zeros(0), []), {"a"})
    assert empty[0].shape == (0, 4) and empty[1].shape == (0,) and empty[2] == []
    boxes = np.array([[0, 0, 10, 10], [5, 5, 20, 20]], np.float32)
    kept = keep_labels((boxes, np.array([0.9, 0.8], np.float32), ["a", "b"]), {"b"})
    assert kept[2] == ["b"] and np.array_equal(kept[0], boxes[1:]) and kept[1].tolist() == pytest.approx([0.8])


def test_score_counts_other_classes_unless_restricted_to_the_frames_gt():
    a, b = [10, 10, 60, 60], [100, 100, 160, 150]
    frames = [_frame([a], ["a"]), _frame([b], ["b"]), _frame([], [])]
    dets = [(np.array([a, b], np.float32), np.array([0.9, 0.95], np.float32), ["a", "b"]),  # b: a false positive
            (np.array([b], np.float32), np.array([0.8], np.float32), ["b"]),
            (np.zeros((0, 4), np.float32), np.zeros(0, np.float32), [])]  # a frame with no object, no detection
    assert score(dets, frames, ["a", "b"]).ap_per_class == pytest.approx({"a": 1.0, "b": 0.5})
    assert score(dets, frames, ["a", "b"], per_frame_gt_classes=True).map == pytest.approx(1.0)
    only_a = score(dets, frames, ["a"])  # untrained classes' GT and detections are ignored
    assert only_a.ap_per_class == pytest.approx({"a": 1.0})
    none = [(np.zeros((0, 4)), np.zeros(0), [])] * 3
    assert score(none, frames, ["a", "b"]).map == 0.0
    with pytest.raises(ValueError, match="frames"):
        score(dets[:2], frames, ["a"])


def test_top1_breakdown_sorts_each_frame_by_its_best_detection():
    a, b = [10, 10, 60, 60], [100, 100, 160, 150]
    frames = [_frame([a], ["a"]), _frame([a], ["a"]), _frame([b], ["b"]), _frame([b], ["b"])]
    dets = [(np.array([b, a], np.float32), np.array([0.2, 0.9], np.float32), ["a", "a"]),  # best: right box
            (np.array([b], np.float32), np.array([0.5], np.float32), ["a"]),  # right label, IoU 0
            (np.array([b], np.float32), np.array([0.5], np.float32), ["a"]),  # wrong label
            (np.zeros((0, 4), np.float32), np.zeros(0, np.float32), [])]  # no detection
    assert top1_breakdown(dets, frames) == {"correct": 0.25, "right_label_bad_box": 0.25, "wrong_label": 0.25,
                                            "no_detection": 0.25}
    assert top1_breakdown([], []) == {"correct": 0.0, "right_label_bad_box": 0.0, "wrong_label": 0.0,
                                      "no_detection": 0.0}


def test_found_boxes_counts_the_truth_covered_by_its_own_label_at_any_score_and_above_cuts_by_score():
    a, b, c = [10, 10, 60, 60], [100, 100, 160, 150], [200, 20, 260, 90]
    frames = [_frame([a, b], ["a", "b"]), _frame([c], ["c"])]
    dets = [(np.array([a, b], np.float32), np.array([0.8, -0.4], np.float32), ["a", "b"]),
            (np.array([c], np.float32), np.array([0.3], np.float32), ["a"])]  # c covered by the wrong label
    assert found_boxes(dets, frames, ["a", "b", "c"]) == (2, 3)
    assert found_boxes(above(dets, 0.0), frames, ["a", "b", "c"]) == (1, 3)  # b's only detection scores below 0
    assert found_boxes(dets, frames, ["b"]) == (1, 1)  # only the classes asked for count
    kept = above(dets, 0.5)
    assert [len(d[2]) for d in kept] == [1, 0] and kept[0][2] == ["a"] and kept[1][0].shape == (0, 4)


def test_time_to_reach_and_speedup_verdict():
    curve = [CurvePoint(10.0, 0.5, 5, 0.2), CurvePoint(20.0, 1.0, 10, 0.7), CurvePoint(30.0, 1.5, 15, 0.9)]
    assert time_to_reach(curve, 0.7) == 20.0
    assert time_to_reach(curve, 0.95) is None
    assert time_to_reach([], 0.1) is None
    assert last_miss(curve, 0.7) == 10.0 and last_miss(curve, 0.1) == 0.0 and last_miss(curve, 0.95) == 30.0
    assert last_miss([], 0.5) == 0.0
    assert speedup_verdict(20.0, 10.0, 300.0, 0.5) == (40.0, 20.0, False, "pass")  # surely >= 20x
    assert speedup_verdict(20.0, 10.0, 300.0, 2.0) == (10.0, 5.0, False, "fail")  # surely < 20x
    assert speedup_verdict(20.0, 10.0, 300.0, 0.75)[3] == "n/a"  # 13x-27x: the evaluations are too coarse
    assert speedup_verdict(None, 300.0, 300.0, 10.0) == (30.0, 30.0, True, "pass")  # never caught up within 30x
    assert speedup_verdict(None, 300.0, 300.0, 30.0) == (10.0, 10.0, True, "n/a")  # a 10x bound proves nothing
    with pytest.raises(ValueError):
        speedup_verdict(None, 0.0, 300.0, 0.0)
    with pytest.raises(ValueError, match="before"):
        speedup_verdict(10.0, 20.0, 300.0, 1.0)


def test_map_gap_needs_a_baseline_that_trained_its_whole_budget():
    full = {"best_map": 0.90, "stopped_because": "budget"}
    assert map_gap_target(0.88, full)["verdict"] == "pass" and map_gap_target(0.88, full)["pass"]
    assert map_gap_target(0.87, full)["value"] == pytest.approx(0.03)
    assert map_gap_target(0.86, full) == {"value": pytest.approx(0.04), "target": "<= 0.03", "pass": False,
                                          "verdict": "fail"}
    assert map_gap_target(0.95, {**full, "stopped_because": "max epochs"})["verdict"] == "pass"
    stopped = map_gap_target(0.88, {**full, "stopped_because": TARGET_REACHED})  # its best is unknown
    assert stopped["verdict"] == "n/a" and not stopped["pass"]


def test_partly_trainable_trunk_trains_only_the_last_blocks():
    trunk = PartlyTrainableTrunk(("s8", "s16", "s32"), trainable_from=11)
    out = trunk(torch.zeros(1, 3, 64, 96))
    assert [tuple(v.shape[1:]) for v in out.values()] == [(40, 8, 12), (112, 4, 6), (320, 2, 3)]
    sum(v.sum() for v in out.values()).backward()
    blocks = trunk.net._blocks
    assert all(p.grad is None for p in blocks[10].parameters())
    assert any(p.grad is not None for p in blocks[11].parameters())
    assert not trunk.training and not trunk.train().training  # BatchNorm statistics stay frozen


def test_configs_reject_bad_values():
    assert frames_per_motion(8, 5) == [2, 2, 2, 1, 1] and sum(frames_per_motion(150, 5)) == 150
    with pytest.raises(ValueError):
        frames_per_motion(5, 0)
    with pytest.raises(ValueError, match="n_objects"):
        DetectorBenchConfig(n_objects=22)
    with pytest.raises(ValueError, match="train_frames"):
        DetectorBenchConfig.quick(train_frames=0)
    assert DetectorBenchConfig.quick().baseline_minutes < DetectorBenchConfig().baseline_minutes
    assert not _config(_parser().parse_args([])).baseline_until_falkon  # the whole budget unless asked
    assert _config(_parser().parse_args(["--quick", "--baseline-until-falkon"])).baseline_until_falkon
    with pytest.raises(ValueError, match="trainable_from"):
        BaselineConfig(trainable_from=17)
    with pytest.raises(ValueError, match="motions"):
        HandheldSpec(5, (), 0)
