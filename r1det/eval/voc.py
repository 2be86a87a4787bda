"""Pascal VOC 2007 detection mAP (11-point interpolated AP at IoU >= 0.5), with the devkit's rules.

Per class, detections of all images are sorted by score (descending, stable for ties). Each is
matched to the GT box of its image with the highest IoU; it is a true positive if that IoU is
>= the threshold and that GT was not matched before, otherwise a false positive (a second hit on
the same GT is a false positive). A detection whose best GT is *difficult* counts as neither, and
difficult GT boxes are not counted in the recall. AP is the mean, over recall thresholds
0, 0.1, ..., 1, of the maximum precision at recall >= threshold (0 where that recall is never
reached). mAP is the mean over the classes that have at least one non-difficult GT box.

Difference from the devkit: IoU uses continuous coordinates (area = (x2 - x1) * (y2 - y1)), not
the devkit's +1 pixel convention, because our boxes are float pixels. Thresholds are exactly k/10.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from r1det.boxes import iou as box_iou

__all__ = ["VocResult", "voc_ap11", "evaluate_detections", "RECALL_THRESHOLDS"]

# k/10 computed exactly (np.arange(0, 1.1, 0.1) would give 0.30000000000000004 and miss recall 0.3).
RECALL_THRESHOLDS = np.arange(11) / 10.0


@dataclass(frozen=True)
class VocResult:
    """mAP (in [0, 1]), AP per class, and the number of non-difficult GT boxes per class."""

    map: float
    ap_per_class: dict[Hashable, float]
    n_gt: dict[Hashable, int]


def voc_ap11(recall: np.ndarray, precision: np.ndarray) -> float:
    """11-point interpolated average precision.

    Args:
        recall: array[K], non-decreasing. precision: array[K] (K may be 0: AP 0).
    Returns:
        mean over t in {0, 0.1, ..., 1} of max(precision[recall >= t]) (0 if empty).
    """
    recall = np.asarray(recall, dtype=np.float64).ravel()
    precision = np.asarray(precision, dtype=np.float64).ravel()
    if recall.shape != precision.shape:
        raise ValueError("recall and precision are expected to have the same length, "
                         f"got {recall.shape} and {precision.shape}")
    total = 0.0
    for t in RECALL_THRESHOLDS:
        above = precision[recall >= t]
        total += float(above.max()) if above.size else 0.0
    return total / len(RECALL_THRESHOLDS)


def _as_boxes(x: Any, what: str) -> np.ndarray:
    arr = np.asarray(x.detach().cpu() if hasattr(x, "detach") else x, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((0, 4))
    if arr.ndim != 2 or arr.shape[1] != 4 or not np.isfinite(arr).all():
        raise ValueError(f"{what} boxes are expected to be a finite array [N, 4] (x1, y1, x2, y2), "
                         f"got shape {arr.shape}")
    return arr


def _as_vector(x: Any, n: int, what: str, dtype: type) -> np.ndarray:
    arr: np.ndarray = np.asarray(x.detach().cpu() if hasattr(x, "detach") else x, dtype=dtype).ravel()
    if arr.shape[0] != n:
        raise ValueError(f"{what} is expected to have {n} entries (one per box), got {arr.shape[0]}")
    return arr


def _check_lengths(detections: Sequence[Any], ground_truth: Sequence[Any]) -> None:
    if len(detections) != len(ground_truth):
        raise ValueError(
            "detections and ground_truth are expected to have one entry per image, "
            f"got {len(detections)} and {len(ground_truth)}"
        )


def evaluate_detections(
    detections: Sequence[tuple[Any, Any, Sequence[Hashable]]],
    ground_truth: Sequence[tuple[Any, Sequence[Hashable]] | tuple[Any, Sequence[Hashable], Any]],
    iou_threshold: float = 0.5,
) -> VocResult:
    """VOC 2007 mAP.

    Args:
        detections: per image ``(boxes [K, 4], scores [K], labels [K])``; boxes xyxy pixels, numpy
            or torch, K may be 0.
        ground_truth: per image ``(boxes [G, 4], labels [G])`` or ``(boxes, labels, difficult [G] bool)``.
        iou_threshold: minimum IoU of a true positive.
    Returns:
        VocResult. With no GT at all, map is 0.0 and the dicts are empty.
    """
    _check_lengths(detections, ground_truth)
    gts, dets = [], []
    for i, (gt, det) in enumerate(zip(ground_truth, detections)):
        g_boxes = _as_boxes(gt[0], f"ground truth of image {i}")
        g_labels = list(gt[1])
        if len(g_labels) != g_boxes.shape[0]:
            raise ValueError(f"ground truth of image {i}: {g_boxes.shape[0]} boxes but {len(g_labels)} labels")
        diff = (_as_vector(gt[2], g_boxes.shape[0], f"difficult of image {i}", bool) if len(gt) > 2
                else np.zeros(g_boxes.shape[0], bool))
        d_boxes = _as_boxes(det[0], f"detection of image {i}")
        d_scores = _as_vector(det[1], d_boxes.shape[0], f"scores of image {i}", np.float64)
        d_labels = list(det[2])
        if len(d_labels) != d_boxes.shape[0]:
            raise ValueError(f"detections of image {i}: {d_boxes.shape[0]} boxes but {len(d_labels)} labels")
        gts.append((g_boxes, g_labels, diff))
        dets.append((d_boxes, d_scores, d_labels))
    n_gt: dict[Hashable, int] = {}
    for _, labels, diff in gts:
        for label, d in zip(labels, diff):
            n_gt[label] = n_gt.get(label, 0) + int(not d)
    classes = [c for c, n in n_gt.items() if n > 0]
    ap = {c: _class_ap(c, dets, gts, iou_threshold, n_gt[c]) for c in classes}
    return VocResult(map=float(np.mean(list(ap.values()))) if ap else 0.0, ap_per_class=ap,
                     n_gt={c: n_gt[c] for c in classes})


def _class_ap(cls: Hashable, dets: list, gts: list, iou_threshold: float, n_pos: int) -> float:
    """AP of one class: best GT of each detection (vectorised per image), then the greedy
    score-ordered matching of the devkit, then precision/recall."""
    scores, best_iou, best_gt, image_of, difficult = [], [], [], [], []
    for i, ((d_boxes, d_scores, d_labels), (g_boxes, g_labels, diff)) in enumerate(zip(dets, gts)):
        sel = np.array([label == cls for label in d_labels], dtype=bool)
        if not sel.any():
            continue
        g_sel = np.array([label == cls for label in g_labels], dtype=bool)
        iou = box_iou(d_boxes[sel], g_boxes[g_sel])  # [k, g]
        scores.append(d_scores[sel])
        image_of.append(np.full(int(sel.sum()), i))
        if iou.shape[1]:
            j = iou.argmax(axis=1)  # first maximum, as the devkit's max()
            best_gt.append(j)
            best_iou.append(iou[np.arange(len(j)), j])
            difficult.append(diff[g_sel][j])
        else:
            best_gt.append(np.zeros(iou.shape[0], dtype=int))
            best_iou.append(np.full(iou.shape[0], -1.0))
            difficult.append(np.zeros(iou.shape[0], dtype=bool))
    if not scores:
        return 0.0
    order = np.argsort(-np.concatenate(scores), kind="stable")
    best_iou_s, best_gt_s = np.concatenate(best_iou)[order], np.concatenate(best_gt)[order]
    image_s, difficult_s = np.concatenate(image_of)[order], np.concatenate(difficult)[order]
    tp = np.zeros(len(order))
    fp = np.zeros(len(order))
    used: set[tuple[int, int]] = set()
    for k in range(len(order)):
        if best_iou_s[k] < iou_threshold:
            fp[k] = 1
        elif difficult_s[k]:
            continue  # matched a difficult box: ignored
        elif (key := (int(image_s[k]), int(best_gt_s[k]))) not in used:
            tp[k] = 1
            used.add(key)
        else:
            fp[k] = 1  # a second detection of an already matched GT
    tp, fp = np.cumsum(tp), np.cumsum(fp)
    recall = tp / n_pos
    precision = tp / np.maximum(tp + fp, np.finfo(np.float64).eps)
    return voc_ap11(recall, precision)
