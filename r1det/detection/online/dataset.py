"""The detector's stored dataset: per frame its proposals, their raw features and its labels.

Features are cached when a frame is added, so retraining a class never re-runs the extractor. The
store answers the three questions training asks for a class: its positives (GT features), a sample
of its negatives (proposals with IoU < 0.3 with every GT of the class, over the whole dataset), and
its box-regression samples (proposals with IoU >= 0.6 plus the GT itself).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch

from r1det.detection.online.box_refiner import match_regression_samples
from r1det.detection.online.minibootstrap import negative_mask

__all__ = ["Frame", "DetectionDataset", "PARTIAL_SOURCE", "confirmed_self_labels"]

#: ``Frame.source`` of a frame annotated only with what the detector itself was sure of (a self-label of the
#: refinement). Such a frame says nothing about what it did not find: its background is a negative only for
#: the classes it labels. (Taken as negatives for every class, 30 self-labels of the one object the model
#: knew well turned the other objects of the table into background and the classes the teacher had just
#: added to AP 0; tests/e2e/test_refinement_phase.py.)
PARTIAL_SOURCE = "refine:self"


@dataclass
class Frame:
    """One annotated image, already through the extractor.

    Attributes:
        proposals: Tensor[R, 4] float32, xyxy pixels (RPN proposals, GT excluded).
        features: Tensor[R, D] raw extractor features (storage dtype, e.g. float16); the detector
            normalises the rows it trains on.
        gt_boxes: Tensor[G, 4] float32, xyxy pixels.
        gt_labels: G class names.
        gt_features: Tensor[G, D] raw features of the GT boxes.
        source: "train:<label>" for frames given to ``train``, "refine" for refinement samples.
        width, height: image size in pixels.
    """

    proposals: torch.Tensor
    features: torch.Tensor
    gt_boxes: torch.Tensor
    gt_labels: list[str]
    gt_features: torch.Tensor
    source: str
    width: int
    height: int

    def gt_of(self, label: str) -> torch.Tensor:
        """Indices LongTensor[g] of this frame's GT boxes with that label."""
        return torch.tensor([i for i, name in enumerate(self.gt_labels) if name == label], dtype=torch.long)

    def to_state(self) -> dict[str, object]:
        return {
            "proposals": self.proposals, "features": self.features, "gt_boxes": self.gt_boxes,
            "gt_labels": list(self.gt_labels), "gt_features": self.gt_features, "source": self.source,
            "width": self.width, "height": self.height,
        }

    @staticmethod
    def from_state(state: dict[str, Any], feature_dim: int) -> Frame:
        """Rebuild from ``to_state()``; ValueError if fields are missing or shapes disagree."""
        try:
            frame = Frame(
                proposals=state["proposals"], features=state["features"], gt_boxes=state["gt_boxes"],
                gt_labels=[str(s) for s in state["gt_labels"]], gt_features=state["gt_features"],
                source=str(state["source"]), width=int(state["width"]), height=int(state["height"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"invalid frame in dataset: {exc!r}") from exc
        tensors = (frame.proposals, frame.features, frame.gt_boxes, frame.gt_features)
        ok = all(isinstance(t, torch.Tensor) and t.ndim == 2 for t in tensors) and (
            frame.proposals.shape[1] == 4 and frame.gt_boxes.shape[1] == 4
            and frame.features.shape == (frame.proposals.shape[0], feature_dim)
            and frame.gt_features.shape == (frame.gt_boxes.shape[0], feature_dim)
            and len(frame.gt_labels) == frame.gt_boxes.shape[0]
        )
        if not ok:
            raise ValueError(f"invalid frame in dataset: inconsistent shapes for feature dimension {feature_dim}")
        return frame


def confirmed_self_labels(frames: Sequence[Frame]) -> tuple[list[Frame], dict[str, int]]:
    """The frames of one refinement update with the self-labels no other annotation confirms left out.

    A partial frame (:data:`PARTIAL_SOURCE`) keeps only its boxes of classes that a full frame of the same
    update (a human's or the tracker's answer) names; a partial frame left without a box is dropped (it
    would add nothing: it gives no negatives of the classes it does not label). A self-label of a class
    nobody named during the round is most likely a wrong one (a distractor, a look-alike, an object of
    another table): on the shifted table, such self-labels made an update of a group of 4 objects retrain up
    to 11 classes (docs/refinement.md). The frames given are not changed (new ones replace trimmed ones).

    Returns:
        (the frames kept, in order; boxes left out per class).
    """
    named = {name for f in frames if f.source != PARTIAL_SOURCE for name in f.gt_labels}
    kept: list[Frame] = []
    left_out: dict[str, int] = {}
    for f in frames:
        if f.source != PARTIAL_SOURCE or set(f.gt_labels) <= named:
            kept.append(f)
            continue
        for name in f.gt_labels:
            if name not in named:
                left_out[name] = left_out.get(name, 0) + 1
        keep = torch.tensor([name in named for name in f.gt_labels], dtype=torch.bool)
        if bool(keep.any()):
            kept.append(dataclasses.replace(f, gt_boxes=f.gt_boxes[keep], gt_features=f.gt_features[keep],
                                            gt_labels=[name for name in f.gt_labels if name in named]))
    return kept, left_out


class DetectionDataset:
    """Frames with cached features, shared by all classes.

    Args:
        feature_dim: D of every stored feature.
    """

    def __init__(self, feature_dim: int) -> None:
        if feature_dim <= 0:
            raise ValueError(f"feature_dim is expected to be > 0, got {feature_dim!r}")
        self.feature_dim = int(feature_dim)
        self.frames: list[Frame] = []

    def __len__(self) -> int:
        return len(self.frames)

    def add(self, frames: list[Frame]) -> None:
        for f in frames:
            if f.features.shape[1:] != (self.feature_dim,) or f.gt_features.shape[1:] != (self.feature_dim,):
                raise ValueError(f"frame features are expected to have dimension {self.feature_dim}")
        self.frames.extend(frames)

    def labels(self) -> list[str]:
        """Class names with at least one GT box, in order of first appearance."""
        seen: dict[str, None] = {}
        for f in self.frames:
            seen.update(dict.fromkeys(f.gt_labels))
        return list(seen)

    def remove_label(self, label: str) -> None:
        """Forget a class's data: drop the frames ``train(label)`` added; strip its boxes elsewhere
        (those frames stay, as negatives for the other classes)."""
        kept = []
        for f in self.frames:
            if f.source == f"train:{label}":
                continue
            keep = torch.tensor([name != label for name in f.gt_labels], dtype=torch.bool)
            if not bool(keep.all()):
                f.gt_boxes, f.gt_features = f.gt_boxes[keep], f.gt_features[keep]
                f.gt_labels = [name for name in f.gt_labels if name != label]
            kept.append(f)
        self.frames = kept

    def clear(self) -> None:
        self.frames = []

    # -- training samples -----------------------------------------------------------------------------
    def positives(self, label: str, proposal_iou: float = 1.0, per_box: int = 0,
                  generator: torch.Generator | None = None) -> torch.Tensor:
        """GT features of the class, and with ``proposal_iou`` < 1 those of the proposals whose IoU with one of its
        GT boxes is at least that: Tensor[P, D] float32 (P may be 0), each frame's GT rows first.

        ``per_box`` > 0 keeps at most that many proposals per GT box of a frame, drawn with ``generator``.
        """
        parts = []
        for f in self.frames:
            if label not in f.gt_labels:  # the membership test first: most frames lack the class
                continue
            gt = f.gt_of(label)
            parts.append(f.gt_features[gt])
            if proposal_iou < 1.0:
                idx, _ = match_regression_samples(f.proposals, f.gt_boxes[gt], proposal_iou)
                cap = per_box * int(gt.numel())
                if 0 < cap < idx.numel():
                    idx = idx[torch.randperm(idx.numel(), generator=generator)[:cap].sort().values]
                parts.append(f.features[idx])
        return torch.cat(parts).float() if parts else torch.zeros(0, self.feature_dim)

    def sample_negatives(self, label: str, n: int, iou_threshold: float, generator: torch.Generator) -> torch.Tensor:
        """Up to n negatives of the class drawn uniformly without replacement from all frames.

        A proposal is a negative when its IoU with every GT box of the class in its frame is below
        ``iou_threshold``; frames without the class give all their proposals, except partial ones
        (:data:`PARTIAL_SOURCE`), which give none.
        Returns:
            Tensor[min(n, available), D] float32, grouped by frame (callers shuffle).
        """
        valid: list[torch.Tensor | None] = []
        counts = []
        for f in self.frames:
            if label not in f.gt_labels and f.source == PARTIAL_SOURCE:
                valid.append(torch.zeros(0, dtype=torch.long))
                counts.append(0)
            elif label not in f.gt_labels:
                valid.append(None)
                counts.append(f.proposals.shape[0])
            else:
                idx = torch.nonzero(negative_mask(f.proposals, f.gt_boxes[f.gt_of(label)], iou_threshold)).flatten()
                valid.append(idx)
                counts.append(int(idx.numel()))
        total = sum(counts)
        if total == 0 or n <= 0:
            return torch.zeros(0, self.feature_dim)
        ends = torch.tensor(counts).cumsum(0)
        chosen = torch.randperm(total, generator=generator)[:n].sort().values
        frame_of = torch.searchsorted(ends, chosen, right=True)
        local = chosen - (ends - torch.tensor(counts))[frame_of]
        frame_ids, per_frame = torch.unique_consecutive(frame_of, return_counts=True)
        parts = []
        for fi, rows in zip(frame_ids.tolist(), local.split(per_frame.tolist())):
            sel = valid[fi]
            parts.append(self.frames[fi].features[rows if sel is None else sel[rows]])
        return torch.cat(parts).float()

    def regression_samples(self, label: str, iou_threshold: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Box-regression samples of the class: proposals with IoU >= threshold with one of its GT
        boxes, plus each GT box itself (zero offset).

        Returns:
            (features Tensor[N, D] float32, proposals Tensor[N, 4], matched GT Tensor[N, 4]).
        """
        feats, props, targets = [], [], []
        for f in self.frames:
            if label not in f.gt_labels:
                continue
            gt = f.gt_of(label)
            boxes = f.gt_boxes[gt]
            idx, matched = match_regression_samples(f.proposals, boxes, iou_threshold)
            feats += [f.features[idx].float(), f.gt_features[gt].float()]
            props += [f.proposals[idx], boxes]
            targets += [matched, boxes]
        if not feats:
            return torch.zeros(0, self.feature_dim), torch.zeros(0, 4), torch.zeros(0, 4)
        return torch.cat(feats), torch.cat(props), torch.cat(targets)

    # -- persistence ------------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, object]:
        return {"feature_dim": self.feature_dim, "frames": [f.to_state() for f in self.frames]}

    def load_state_dict(self, state: dict[str, object]) -> None:
        frames = state.get("frames")
        if not isinstance(frames, list):
            raise ValueError("invalid dataset: 'frames' is expected to be a list")
        self.frames = [Frame.from_state(s, self.feature_dim) for s in frames]
