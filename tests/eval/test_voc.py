"""VOC 2007 mAP: hand-computed cases and a cross-check against pycocotools' COCOeval."""

from __future__ import annotations

import contextlib
import io

import numpy as np
import pytest
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from r1det.boxes import iou as box_iou
from r1det.eval.voc import RECALL_THRESHOLDS, evaluate_detections, voc_ap11

A = [0.0, 0.0, 10.0, 10.0]
B = [20.0, 20.0, 30.0, 30.0]
EMPTY = (np.zeros((0, 4)), np.zeros(0), [])


def det(boxes, scores, labels):
    return (np.array(boxes, dtype=float).reshape(-1, 4), np.array(scores, dtype=float), list(labels))


def gt(boxes, labels, difficult=None):
    b = np.array(boxes, dtype=float).reshape(-1, 4)
    return (b, list(labels)) if difficult is None else (b, list(labels), np.array(difficult, bool))


def test_voc_ap11_by_hand():
    assert voc_ap11(np.array([]), np.array([])) == 0.0
    assert voc_ap11(np.array([0.5, 1.0]), np.array([1.0, 1.0])) == 1.0
    # recall 0.5 at precision 1, then recall 1.0 at precision 0.5: 6 thresholds at 1, 5 at 0.5
    assert voc_ap11(np.array([0.5, 1.0]), np.array([1.0, 0.5])) == pytest.approx((6 * 1 + 5 * 0.5) / 11)
    # recall exactly 0.3 reaches threshold 0.3
    assert voc_ap11(np.array([0.3]), np.array([1.0])) == pytest.approx(4 / 11)
    with pytest.raises(ValueError, match="same length"):
        voc_ap11(np.array([0.1]), np.array([0.1, 0.2]))


def test_perfect_detection():
    r = evaluate_detections([det([A, B], [0.9, 0.8], ["a", "b"])], [gt([A, B], ["a", "b"])])
    assert r.map == 1.0 and r.ap_per_class == {"a": 1.0, "b": 1.0} and r.n_gt == {"a": 1, "b": 1}


def test_one_false_positive_above_the_true_positive():
    # FP first (precision 0 at recall 0), then TP: recall 1 at precision 0.5 -> AP 0.5
    r = evaluate_detections([det([B, A], [0.9, 0.8], ["a", "a"])], [gt([A], ["a"])])
    assert r.ap_per_class["a"] == pytest.approx(0.5)
    # FP below the TP does not hurt
    r = evaluate_detections([det([A, B], [0.9, 0.8], ["a", "a"])], [gt([A], ["a"])])
    assert r.ap_per_class["a"] == 1.0


def test_duplicate_detection_is_a_false_positive():
    # two GTs; the duplicate on GT 1 comes second: TP, FP, TP -> rec .5 p 1, rec .5 p .5, rec 1 p 2/3
    r = evaluate_detections(
        [det([A, [0.5, 0.0, 10.5, 10.0], B], [0.9, 0.8, 0.7], ["a"] * 3)], [gt([A, B], ["a", "a"])]
    )
    assert r.ap_per_class["a"] == pytest.approx((6 * 1.0 + 5 * 2 / 3) / 11)


def test_missed_gt_and_wrong_label_and_class_without_detections():
    # class a: one of two GT found -> recall 0.5 at precision 1 -> 6/11; class b: no detection -> 0
    r = evaluate_detections(
        [det([A, B], [0.9, 0.8], ["a", "c"]), EMPTY],
        [gt([A, B], ["a", "b"]), gt([A], ["a"])],
    )
    assert r.ap_per_class == pytest.approx({"a": 6 / 11, "b": 0.0})
    assert "c" not in r.ap_per_class  # no GT of c: not in the mean, its detections are ignored
    assert r.map == pytest.approx(3 / 11)


def test_empty_detections_and_no_boxes_at_all():
    r = evaluate_detections([EMPTY, EMPTY], [gt([A], ["a"]), gt([], [])])
    assert r.map == 0.0 and r.ap_per_class == {"a": 0.0}
    r = evaluate_detections([EMPTY], [gt([], [])])
    assert r.map == 0.0 and r.ap_per_class == {} and r.n_gt == {}
    r = evaluate_detections([], [])
    assert r.map == 0.0
    r = evaluate_detections([det([A], [0.5], ["a"])], [gt([], [])])
    assert r.ap_per_class == {}


def test_difficult_is_ignored():
    # the detection on the difficult box neither helps nor hurts; the difficult box is not counted
    r = evaluate_detections(
        [det([A, B], [0.9, 0.8], ["a", "a"])], [gt([A, B], ["a", "a"], difficult=[True, False])]
    )
    assert r.n_gt == {"a": 1} and r.ap_per_class["a"] == 1.0
    r = evaluate_detections([det([A], [0.9], ["a"])], [gt([A], ["a"], difficult=[True])])
    assert r.ap_per_class == {}  # only difficult GT: class not evaluated


def test_iou_threshold_and_torch_input():
    import torch

    half = [0.0, 0.0, 10.0, 5.0]  # IoU 0.5 with A exactly
    r = evaluate_detections([(torch.tensor([half]), torch.tensor([0.9]), ["a"])], [(torch.tensor([A]), ["a"])])
    assert r.map == 1.0
    r = evaluate_detections([det([half], [0.9], ["a"])], [gt([A], ["a"])], iou_threshold=0.6)
    assert r.map == 0.0
    assert box_iou(np.zeros((0, 4)), np.array([A])).shape == (0, 1)


def test_errors():
    with pytest.raises(ValueError, match="one entry per image"):
        evaluate_detections([EMPTY], [])
    with pytest.raises(ValueError, match=r"\[N, 4\]"):
        evaluate_detections([det([A], [1.0], ["a"])], [(np.zeros((1, 3)), ["a"])])
    with pytest.raises(ValueError, match="labels"):
        evaluate_detections([det([A], [1.0], ["a", "b"])], [gt([A], ["a"])])
    with pytest.raises(ValueError, match="scores"):
        evaluate_detections([(np.array([A]), np.array([1.0, 2.0]), ["a"])], [gt([A], ["a"])])


def random_dataset(seed: int, n_images: int = 30, classes=("a", "b", "c")):
    """GT of a class in an image lie in disjoint grid cells, so a detection can overlap at most one GT
    of its class by IoU >= 0.5: there VOC's and COCO's matching rules coincide."""
    rng = np.random.default_rng(seed)
    dets, gts = [], []
    for _ in range(n_images):
        g_boxes, g_labels, d_boxes, d_scores, d_labels = [], [], [], [], []
        cells = rng.permutation(16)[: rng.integers(0, 6)]
        for cell in cells:
            x0, y0 = (cell % 4) * 100.0, (cell // 4) * 100.0
            box = np.array([x0 + 10, y0 + 10, x0 + 10 + rng.uniform(30, 60), y0 + 10 + rng.uniform(30, 60)])
            label = classes[rng.integers(len(classes))]
            g_boxes.append(box)
            g_labels.append(label)
            for _ in range(rng.integers(0, 4)):  # jittered hits, some below IoU 0.5, some duplicates
                d_boxes.append(box + rng.normal(0, 6, 4))
                d_labels.append(label if rng.random() < 0.85 else classes[rng.integers(len(classes))])
                d_scores.append(rng.random())
        for _ in range(rng.integers(0, 3)):  # background false positives
            xy = rng.uniform(0, 350, 2)
            d_boxes.append(np.concatenate([xy, xy + rng.uniform(20, 50, 2)]))
            d_labels.append(classes[rng.integers(len(classes))])
            d_scores.append(rng.random())
        gts.append((np.array(g_boxes).reshape(-1, 4), g_labels))
        dets.append((np.array(d_boxes).reshape(-1, 4), np.array(d_scores), d_labels))
    return dets, gts


def coco_ap(dets, gts, classes):
    """Per-class AP from COCOeval at IoU 0.5, 11 recall thresholds, area 'all', no detection cap."""
    cat_ids = {c: i + 1 for i, c in enumerate(classes)}
    images, anns, results = [], [], []
    for img, ((g_boxes, g_labels), (d_boxes, d_scores, d_labels)) in enumerate(zip(gts, dets)):
        images.append({"id": img, "width": 500, "height": 500})
        for b, label in zip(g_boxes, g_labels):
            w, h = b[2] - b[0], b[3] - b[1]
            anns.append({"id": len(anns) + 1, "image_id": img, "category_id": cat_ids[label],
                         "bbox": [b[0], b[1], w, h], "area": w * h, "iscrowd": 0})
        for b, s, label in zip(d_boxes, d_scores, d_labels):
            results.append({"image_id": img, "category_id": cat_ids[label],
                            "bbox": [b[0], b[1], b[2] - b[0], b[3] - b[1]], "score": float(s)})
    with contextlib.redirect_stdout(io.StringIO()):
        coco_gt = COCO()
        coco_gt.dataset = {"images": images, "annotations": anns,
                           "categories": [{"id": i, "name": c} for c, i in cat_ids.items()]}
        coco_gt.createIndex()
        coco_dt = coco_gt.loadRes(results)
        ev = COCOeval(coco_gt, coco_dt, "bbox")
        ev.params.iouThrs = np.array([0.5])
        # exactly k/10, like ours; np.linspace(0, 1, 11)[3] is 0.30000000000000004 and would miss
        # a recall of exactly 3/10, the only place the two definitions would then differ
        ev.params.recThrs = RECALL_THRESHOLDS.copy()
        ev.params.maxDets = [10_000]
        ev.params.areaRng = [[0, 1e10]]
        ev.params.areaRngLbl = ["all"]
        ev.evaluate()
        ev.accumulate()
    precision = ev.eval["precision"][0, :, :, 0, 0]  # [R, K]
    return {c: float(precision[:, cat_ids[c] - 1].mean()) for c in classes if (precision[:, cat_ids[c] - 1] >= 0).all()}


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_matches_cocoeval_on_random_data(seed):
    classes = ("a", "b", "c")
    dets, gts = random_dataset(seed)
    ours = evaluate_detections(dets, gts)
    theirs = coco_ap(dets, gts, classes)
    assert set(ours.ap_per_class) == set(theirs)
    # COCOeval's precision envelope at a recall threshold is max precision at recall >= t, the
    # same as VOC's 11-point rule; the only numerical difference is its tp / (tp + fp + spacing(1))
    for c in theirs:
        assert ours.ap_per_class[c] == pytest.approx(theirs[c], abs=1e-12)
    assert ours.map == pytest.approx(np.mean(list(theirs.values())), abs=1e-12)
    assert 0.0 < ours.map < 1.0  # the data is neither trivial nor hopeless
