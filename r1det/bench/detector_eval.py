"""Scoring of the detector benchmark: detections of a model on labelled frames -> VOC07 mAP.

Both models (the on-line detector and the fine-tuned baseline) are scored by the same function, on the
same frames, with :func:`r1det.eval.voc.evaluate_detections` (11-point AP at IoU 0.5).
"""

from __future__ import annotations

from collections.abc import Collection, Sequence

import numpy as np
from tqdm import tqdm

from r1det.boxes import iou as box_iou
from r1det.detection.pretrain.data import LabelledFrame
from r1det.eval.voc import VocResult, evaluate_detections

__all__ = ["Dets", "above", "as_dets", "found_boxes", "label_errors", "predict_online", "keep_labels", "score",
           "top1_breakdown"]

#: Detections of one image: (boxes float32 [K, 4] xyxy pixels, scores float32 [K], K labels), best first.
Dets = tuple[np.ndarray, np.ndarray, list[str]]


def predict_online(detector, frames: Sequence[LabelledFrame], desc: str = "predict",
                   score_threshold: float | None = None) -> list[Dets]:
    """``OnlineDetector.predict`` on every frame (progress bar), as numpy; ``score_threshold`` replaces the
    detector's (``-math.inf``: every detection, as VOC mAP ranks them)."""
    out: list[Dets] = []
    for f in tqdm(frames, desc=desc, unit="frame", mininterval=2, leave=False):
        out.append(as_dets(detector.predict(f.image, score_threshold)))
    return out


def as_dets(result) -> Dets:
    """An ``OnlineDetector.predict`` result as numpy :data:`Dets`."""
    return result.boxes.numpy().reshape(-1, 4), result.scores.numpy().reshape(-1), list(result.labels)


def above(dets: Sequence[Dets], threshold: float) -> list[Dets]:
    """The detections scoring above ``threshold`` (order kept): ``predict`` at that threshold, from a
    prediction at a lower one (``OnlineDetector.predict``)."""
    out: list[Dets] = []
    for boxes, scores, labels in dets:
        keep = np.asarray(scores).reshape(-1) > threshold
        out.append((np.asarray(boxes, np.float32).reshape(-1, 4)[keep], np.asarray(scores, np.float32)[keep],
                    [lab for lab, k in zip(labels, keep) if k]))
    return out


def found_boxes(dets: Sequence[Dets], frames: Sequence[LabelledFrame], classes: Collection[str],
                iou: float = 0.5) -> tuple[int, int]:
    """How many ground-truth boxes of ``classes`` some detection of their own label covers at IoU >= ``iou``,
    at any score, and how many there are: the recall a ranked mAP reaches at its end."""
    found = total = 0
    for (boxes, _, labels), f in zip(dets, frames):
        boxes = np.asarray(boxes, np.float32).reshape(-1, 4)
        for label, gt in zip(f.labels, f.boxes.reshape(-1, 4)):
            if label not in classes:
                continue
            total += 1
            mine = boxes[[lab == label for lab in labels]]
            found += bool(len(mine)) and float(box_iou(mine, gt[None]).max()) >= iou
    return found, total


#: The fates :func:`label_errors` counts.
LABEL_FATES = ("right", "grown", "shrunk", "shifted", "gone", "missed", "at_border")


def label_errors(annotations: Sequence[tuple[np.ndarray, list[str]]], frames: Sequence[LabelledFrame],
                 classes: Collection[str], iou: float = 0.5, grow: float = 1.5, border_px: float = 2.0
                 ) -> dict[str, int]:
    """What went wrong with annotations (a tracker's boxes, say), box by box, against their frames' truth.

    Args:
        annotations: per frame, (boxes float32 [K, 4] xyxy pixels, K labels). frames: the same frames' truth
            (ground-truth boxes are occlusion-aware: only the visible pixels count).
        classes: the labels counted. iou: a box is right at IoU >= ``iou`` with its label's ground truth.
        grow: a wrong box this many times the ground truth's area (or 1/``grow``) is "grown" ("shrunk").
        border_px: a ground-truth box within this many pixels of the image's edge is cut by it.
    Returns:
        counts of annotated boxes: "right"; wrong with the object in view: "grown" (e.g. it kept the hidden part
        of an object now partly occluded or leaving the image), "shrunk", "shifted" (about the right size, in the
        wrong place); "gone" (the label's object is not in the frame's truth: out of view or hidden). And of
        ground-truth boxes: "missed" (no box of its label in an annotated frame). "at_border": of the wrong and
        missed ones, those whose ground truth touches the image's edge.
    """
    out = dict.fromkeys(LABEL_FATES, 0)
    for (boxes, labels), f in zip(annotations, frames):
        boxes = np.asarray(boxes, np.float32).reshape(-1, 4)
        h, w = f.image.shape[:2]
        truth = {lab: b for lab, b in zip(f.labels, f.boxes.reshape(-1, 4)) if lab in classes}
        cut = {lab: bool(b[0] <= border_px or b[1] <= border_px or b[2] >= w - border_px or b[3] >= h - border_px)
               for lab, b in truth.items()}
        for box, label in zip(boxes, labels):
            if label not in classes:
                continue
            gt = truth.get(label)
            if gt is None:
                out["gone"] += 1
                continue
            if float(box_iou(box[None], gt[None])[0, 0]) >= iou:
                out["right"] += 1
                continue
            ratio = float(np.prod(box[2:] - box[:2]) / max(1e-6, float(np.prod(gt[2:] - gt[:2]))))
            out["grown" if ratio > grow else "shrunk" if ratio < 1 / grow else "shifted"] += 1
            out["at_border"] += cut[label]
        for label in set(truth) - set(labels):
            out["missed"] += 1
            out["at_border"] += cut[label]
    return out


def keep_labels(det: Dets, allowed: Collection[str]) -> Dets:
    """The detections whose label is in ``allowed`` (order kept). Empty input gives empty output."""
    boxes, scores, labels = det
    keep = np.array([lab in allowed for lab in labels], dtype=bool).reshape(-1)
    return (np.asarray(boxes, np.float32).reshape(-1, 4)[keep], np.asarray(scores, np.float32).reshape(-1)[keep],
            [lab for lab, k in zip(labels, keep) if k])


def score(dets: Sequence[Dets], frames: Sequence[LabelledFrame], classes: Collection[str],
          per_frame_gt_classes: bool = False) -> VocResult:
    """VOC07 mAP of ``dets`` against the frames' ground truth, over the trained ``classes``.

    Ground truth of objects outside ``classes`` is ignored (an untrained object cannot be detected).
    With ``per_frame_gt_classes`` a frame's detections count only for the classes present in its own
    ground truth (the table-top rule of the paper's Table I: a group's sequence is scored on that
    group's objects); otherwise every detection counts, so a confusion with another object is a false
    positive.
    """
    if len(dets) != len(frames):
        raise ValueError(f"got detections for {len(dets)} frames, expected {len(frames)}")
    allowed = set(classes)
    gts, kept = [], []
    for det, f in zip(dets, frames):
        keep = [lab in allowed for lab in f.labels]
        labels = [lab for lab, k in zip(f.labels, keep) if k]
        gts.append((f.boxes.reshape(-1, 4)[np.array(keep, dtype=bool)], labels))
        kept.append(keep_labels(det, set(labels) if per_frame_gt_classes else allowed))
    return evaluate_detections(kept, gts)


def top1_breakdown(dets: Sequence[Dets], frames: Sequence[LabelledFrame], iou: float = 0.5) -> dict[str, float]:
    """Where single-object frames go wrong: the fate of each frame's best-scoring detection.

    Args:
        dets: per frame, detections best first (as ``predict_online``). frames: one GT box each (hand-held).
    Returns:
        fractions of the frames (summing to 1): "correct" (right label, IoU >= ``iou`` with the GT),
        "right_label_bad_box", "wrong_label", "no_detection"; 0.0 each for no frames.
    """
    counts = {"correct": 0, "right_label_bad_box": 0, "wrong_label": 0, "no_detection": 0}
    for (boxes, scores, labels), f in zip(dets, frames):
        if len(labels) == 0:
            counts["no_detection"] += 1
            continue
        k = int(np.argmax(scores))
        if labels[k] not in f.labels:
            counts["wrong_label"] += 1
            continue
        gt = f.boxes.reshape(-1, 4)[[lab == labels[k] for lab in f.labels]]
        good = box_iou(np.asarray(boxes).reshape(-1, 4)[k:k + 1], gt).max() >= iou
        counts["correct" if good else "right_label_bad_box"] += 1
    n = max(1, len(frames))
    return {key: v / n for key, v in counts.items()}
