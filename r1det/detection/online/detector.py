"""The on-line detector: an injected feature extractor, one FALKON classifier (trained with
Minibootstrap) and one RLS box refiner per class, and the stored dataset they are trained from.

``train`` adds a class from frames with boxes (or replaces that class), ``refine`` appends
annotated frames and retrains only the classes they touch, ``predict`` scores the proposals of an
image with every classifier, keeps scores above the threshold, runs per-class NMS, keeps the best
detections and refines their boxes (DESIGN.md §5).
"""

from __future__ import annotations

import dataclasses
import inspect
import logging
import math
import os
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torchvision.ops import batched_nms, box_iou, nms

from r1det.detection.offline.extractor_protocol import ProposalFeatures
from r1det.detection.online.box_refiner import BoxRefiner
from r1det.detection.online.config import OnlineDetectorConfig
from r1det.detection.online.dataset import PARTIAL_SOURCE, DetectionDataset, Frame, confirmed_self_labels
from r1det.detection.online.falkon import Falkon, GaussianKernel
from r1det.detection.online.inputs import check_image, check_label, parse_boxes
from r1det.detection.online.minibootstrap import Minibootstrap
from r1det.detection.online.stacked_scorer import StackedScorer
from r1det.detection.precision import resolve_dtype
from r1det.detection.serialization import atomic_save, load_checked
from r1det.files import FileError, short

__all__ = ["DetectionResult", "ClassReport", "OnlineDetector", "MODEL_VERSION", "DATASET_VERSION"]

MODEL_VERSION = 1
DATASET_VERSION = 1
_LOG = logging.getLogger(__name__)
_MODEL_KIND = "r1det-model"
_DATASET_KIND = "r1det-dataset"


@dataclass(frozen=True)
class DetectionResult:
    """The detections of one image, best first (the library result; the bus message is ``r1det.bus.Detections``).

    Attributes:
        boxes: Tensor[K, 4] float32, xyxy pixels (refined). scores: Tensor[K] float32 (> threshold).
        labels: K class names.
    """

    boxes: torch.Tensor
    scores: torch.Tensor
    labels: list[str]

    @staticmethod
    def empty() -> DetectionResult:
        return DetectionResult(torch.zeros(0, 4), torch.zeros(0), [])

    def __len__(self) -> int:
        return len(self.labels)


@dataclass(frozen=True)
class ClassReport:
    """What training one class used: GT positives, negatives drawn, cache size at the end,
    Minibootstrap batches run, box-regression samples."""

    label: str
    n_positives: int
    n_negatives: int
    n_hard_negatives: int
    n_batches: int
    n_regression_samples: int


class OnlineDetector:
    """On-line detector.

    Args:
        extractor: proposals and features (see ``extractor_protocol.ProposalFeatures``).
        config: training and post-processing configuration.
    """

    def __init__(self, extractor: ProposalFeatures, config: OnlineDetectorConfig | None = None) -> None:
        if not isinstance(extractor, ProposalFeatures):
            raise ValueError("extractor is expected to implement ProposalFeatures (extract, feature_dim, normalizer)")
        self.extractor = extractor
        self.config = config or OnlineDetectorConfig()
        self.feature_dim = int(extractor.feature_dim)
        self._extractor_takes_boxes = _accepts_keyword(extractor.extract, "boxes")
        if not self._extractor_takes_boxes:
            _LOG.warning(
                "extractor.extract has no 'boxes' argument: GT features are approximated by those of the "
                "best-overlapping proposal (see extractor_protocol.ProposalFeatures.extract)"
            )
        self.dataset = DetectionDataset(self.feature_dim)
        self._classifiers: dict[str, Falkon] = {}
        self._refiners: dict[str, BoxRefiner] = {}
        #: strings saved with the model and restored by load_model (the service records the refinement
        #: round a model includes here: see detection/service/journal.py)
        self.meta: dict[str, str] = {}
        # one kernel product for all classes at inference, rebuilt when any classifier changes
        self._scorer: StackedScorer | None = None
        self._scorer_for: list[Falkon] = []  # the classifiers it was built from (held, compared by identity)

    @property
    def classes(self) -> list[str]:
        """Trained class names, in order of creation."""
        return list(self._classifiers)

    # -- learning ------------------------------------------------------------------------------------
    def train(self, label: str, frames_with_boxes: Sequence[tuple[np.ndarray, Any]]) -> ClassReport:
        """Learn a class from frames, each ``(image uint8 [H, W, 3], box [4] or boxes [G, 4])``.

        An existing class is replaced: once the new frames are extracted, its model and all its data
        are forgotten (see ``forget``). Only this class is (re)trained; if training fails the class
        is absent afterwards. Equal to ``train_prepared(label, prepare(label, frames_with_boxes))``.
        """
        return self.train_prepared(label, self.prepare(label, frames_with_boxes))

    def prepare(self, label: str, frames_with_boxes: Sequence[tuple[np.ndarray, Any]]) -> list[Frame]:
        """The slow half of ``train``: check and extract the frames (proposals and features), without
        changing the detector, so a caller can extract while frames are still being collected."""
        label = check_label(label)
        if len(frames_with_boxes) == 0:
            raise ValueError(f"train {label!r}: the frame list is empty; at least one (image, box) pair is expected")
        images = [check_image(img, i) for i, (img, _) in enumerate(frames_with_boxes)]
        boxes = [parse_boxes(b, f"frame {i}") for i, (_, b) in enumerate(frames_with_boxes)]
        return self._make_frames(images, boxes, [[label] * b.shape[0] for b in boxes], f"train:{label}")

    def train_prepared(self, label: str, frames: Sequence[Frame]) -> ClassReport:
        """The fast half of ``train``: replace the class ``label`` with one trained on frames from ``prepare``."""
        label = check_label(label)
        if sum(len(f.gt_labels) for f in frames) == 0:
            raise ValueError(f"train {label!r}: no boxes in any frame; at least one box is expected")
        if any(f.gt_labels and set(f.gt_labels) != {label} for f in frames):
            raise ValueError(f"train {label!r}: the frames were prepared for another label")
        self.forget(label, missing_ok=True)  # extraction succeeded: now replace the old class
        self.dataset.add(list(frames))
        try:
            return self._train_class(label, self.config.minibootstrap.n_batches)
        except Exception:
            self.forget(label, missing_ok=True)  # no half-trained class left behind
            raise

    def refine(self, samples: Sequence[tuple[np.ndarray, Sequence[tuple[str, Any]]]],
               partial: Sequence[bool] | None = None) -> list[ClassReport]:
        """Append annotated frames ``(image, [(label, box [4]), ...])`` to the dataset and retrain
        only the classes they mention (a new label creates a class), with
        ``refine_extra_batches`` more Minibootstrap batches. A frame with no annotation adds negatives.
        ``partial`` marks self-labels (see ``prepare_refinement``).
        Equal to ``refine_prepared(prepare_refinement(samples, partial))``.
        """
        return self.refine_prepared(self.prepare_refinement(samples, partial))

    def prepare_refinement(self, samples: Sequence[tuple[np.ndarray, Sequence[tuple[str, Any]]]],
                           partial: Sequence[bool] | None = None) -> list[Frame]:
        """The slow half of ``refine``: check and extract the annotated frames, without changing the
        detector, so a caller can extract while annotations are still coming.

        ``partial[i]`` True: sample i holds only what the detector itself was sure of (a self-label), so its
        background is no negative of the classes it does not label (``dataset.PARTIAL_SOURCE``).
        """
        if len(samples) == 0:
            raise ValueError("refine: the sample list is empty; at least one (image, annotations) pair is expected")
        if partial is not None and len(partial) != len(samples):
            raise ValueError(f"refine: {len(partial)} partial flags for {len(samples)} samples")
        images, boxes, labels = [], [], []
        for i, (img, pairs) in enumerate(samples):
            images.append(check_image(img, i))
            names = [check_label(name) for name, _ in pairs]
            parsed = [parse_boxes(box, f"sample {i}") for _, box in pairs]
            if any(p.shape[0] != 1 for p in parsed):
                raise ValueError(f"sample {i}: each annotation is expected to be (label, one box [4])")
            boxes.append(torch.cat(parsed) if parsed else torch.zeros(0, 4))
            labels.append(names)
        frames = self._make_frames(images, boxes, labels, "refine")
        for frame, is_partial in zip(frames, partial or ()):
            if is_partial:
                frame.source = PARTIAL_SOURCE
        return frames

    def refine_prepared(self, frames: Sequence[Frame], confirm_self_labels: bool | None = None) -> list[ClassReport]:
        """The fast half of ``refine``: add frames from ``prepare_refinement`` and retrain the classes they mention.

        With ``confirm_self_labels`` (None: the config's), the boxes of self-labelled frames are kept only for
        classes the update's other frames name (``dataset.confirmed_self_labels``).
        """
        if len(frames) == 0:
            raise ValueError("refine: the sample list is empty; at least one (image, annotations) pair is expected")
        frames = list(frames)
        if self.config.confirm_self_labels if confirm_self_labels is None else confirm_self_labels:
            frames, left_out = confirmed_self_labels(frames)
            if left_out:
                _LOG.info("refine: self-labelled boxes of classes no other annotation names, left out: %s", left_out)
            if not frames:
                return []
        self.dataset.add(frames)
        touched = list(dict.fromkeys(name for f in frames for name in f.gt_labels))
        n_batches = self.config.minibootstrap.n_batches + self.config.refine_extra_batches
        return [self._train_class(name, n_batches) for name in touched]

    def retrain(self, labels: Iterable[str] | None = None) -> list[ClassReport]:
        """Retrain classes from the stored dataset (all labels in it when None), e.g. after ``load_dataset``."""
        names = self.dataset.labels() if labels is None else [check_label(n) for n in labels]
        for name in names:
            if name not in self.dataset.labels():
                raise ValueError(f"unknown class {name!r}: the dataset has no box of it "
                                 f"(known: {self.dataset.labels()})")
        return [self._train_class(name, self.config.minibootstrap.n_batches) for name in names]

    def forget(self, label: str, missing_ok: bool = False) -> None:
        """Drop a class: its classifier, its refiner and its data (the frames ``train(label)`` added;
        its boxes in refinement frames, which stay as negatives of the other classes). Other classes
        are not retrained."""
        if label not in self._classifiers and label not in self.dataset.labels() and not missing_ok:
            raise ValueError(f"unknown class {label!r}; known classes: {self.classes}")
        self._classifiers.pop(label, None)
        self._refiners.pop(label, None)
        self.dataset.remove_label(label)

    def forget_all(self) -> None:
        """Drop every class and the whole dataset."""
        self._classifiers.clear()
        self._refiners.clear()
        self.dataset.clear()

    def _make_frames(
        self, images: list[np.ndarray], boxes: list[torch.Tensor], labels: list[list[str]], source: str
    ) -> list[Frame]:
        """Extract (in batches) and cache proposals + raw features of annotated images."""
        frames = []
        storage = getattr(torch, self.config.storage_dtype)
        step = self.config.extract_batch_size
        for start in range(0, len(images), step):
            outputs = self._extract(images[start : start + step], "train", boxes[start : start + step])
            for k, (props, feats) in enumerate(outputs):
                g = boxes[start + k].shape[0]
                img = images[start + k]
                frames.append(Frame(
                    proposals=props[g:].float().contiguous(), features=feats[g:].to(storage).contiguous(),
                    gt_boxes=boxes[start + k].float(), gt_labels=list(labels[start + k]),
                    gt_features=feats[:g].to(storage).contiguous(), source=source,
                    width=int(img.shape[1]), height=int(img.shape[0]),
                ))
        return frames

    def _extract(
        self, images: list[np.ndarray], mode: str, boxes: list[torch.Tensor] | None = None
    ) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Run the extractor and check what it returns (features stay raw)."""
        if boxes is None:
            outputs = self.extractor.extract(images, mode=mode)  # type: ignore[arg-type]
        elif self._extractor_takes_boxes:
            outputs = self.extractor.extract(images, mode=mode, boxes=boxes)  # type: ignore[arg-type]
        else:
            outputs = _prepend_nearest_proposal_features(self.extractor.extract(images, mode=mode), boxes)  # type: ignore[arg-type]
        if len(outputs) != len(images):
            raise ValueError(f"extractor returned {len(outputs)} results for {len(images)} images")
        result = []
        for i, (props, feats) in enumerate(outputs):
            g = 0 if boxes is None else boxes[i].shape[0]
            if (props.ndim != 2 or props.shape[1] != 4 or feats.shape != (props.shape[0], self.feature_dim)
                    or props.shape[0] < g):
                raise ValueError(
                    f"extractor output {i} is expected as proposals [R >= {g}, 4] and features [R, {self.feature_dim}],"
                    f" got {tuple(props.shape)} and {tuple(feats.shape)}"
                )
            result.append((props.float().cpu(), feats.cpu()))
        return result

    def _normalise(self, feats: torch.Tensor, inplace: bool = True) -> torch.Tensor:
        """The extractor's normalisation; in place by default, for fresh tensors from the dataset."""
        if self.extractor.normalizer is None:
            return feats
        return self.extractor.normalizer(feats, inplace=inplace)

    def _train_class(self, label: str, n_batches: int) -> ClassReport:
        """Minibootstrap the classifier and fit the refiner of one class from the dataset."""
        cfg = self.config
        seed = (cfg.minibootstrap.seed + zlib.crc32(label.encode())) % (2**31)
        mb_cfg = dataclasses.replace(cfg.minibootstrap, n_batches=n_batches, seed=seed)
        gen = torch.Generator().manual_seed(seed)
        positives = self._normalise(self.dataset.positives(label, mb_cfg.positive_iou, mb_cfg.positives_per_box,
                                                           gen))
        if positives.shape[0] == 0:
            raise ValueError(f"class {label!r} has no ground-truth box in the dataset")
        negatives = self._normalise(self.dataset.sample_negatives(label, n_batches * mb_cfg.batch_size,
                                                                  mb_cfg.negative_iou, gen))
        if negatives.shape[0] == 0:
            raise ValueError(f"class {label!r} has no negative proposal (IoU < {mb_cfg.negative_iou}) in the dataset")
        result = Minibootstrap(mb_cfg).fit(positives, negatives)
        feats, props, targets = self.dataset.regression_samples(label, cfg.refiner.positive_iou)
        refiner = BoxRefiner(cfg.refiner).fit(self._normalise(feats), props, targets)
        self._classifiers[label] = result.classifier
        self._refiners[label] = refiner
        return ClassReport(label, int(positives.shape[0]), int(negatives.shape[0]),
                           int(result.hard_negative_indices.numel()), result.n_batches, int(feats.shape[0]))

    # -- inference -------------------------------------------------------------------------------------
    def predict(self, image: np.ndarray, score_threshold: float | None = None) -> DetectionResult:
        """Detect the known classes in one image uint8 [H, W, 3], best first. ``score_threshold`` replaces the
        configured one for this call: ``-math.inf`` keeps every detection (at most ``max_detections``), as VOC
        mAP ranks them. The detections above a threshold t are the same with any lower one (NMS only removes a
        box for a higher-scoring one), so a caller may predict once with a low threshold and cut at t after."""
        if math.isnan(threshold := self.config.score_threshold if score_threshold is None else float(score_threshold)):
            raise ValueError("predict: score_threshold is NaN; a number (or -inf for every detection) is expected")
        image = check_image(image, 0)
        if not self._classifiers:
            return DetectionResult.empty()
        proposals, feats = self._extract([image], "test")[0]
        if proposals.shape[0] == 0:
            return DetectionResult.empty()
        feats = self._normalise(feats.float(), inplace=False)  # the extractor may keep its output
        names = self.classes
        scores = self._stacked_scorer()(feats)  # [R, C]
        rows, cols = torch.nonzero(scores > threshold, as_tuple=True)
        if rows.numel() == 0:
            return DetectionResult.empty()
        cand_scores = scores[rows, cols]
        keep = batched_nms(proposals[rows], cand_scores, cols, self.config.nms_iou)
        if self.config.class_nms_iou < 1.0:  # keep is sorted by score, as nms wants its input
            keep = keep[nms(proposals[rows[keep]], cand_scores[keep], self.config.class_nms_iou)]
        rows, cols, cand_scores = (t[keep[: self.config.max_detections]] for t in (rows, cols, cand_scores))
        boxes = torch.empty(rows.numel(), 4)
        size = (int(image.shape[1]), int(image.shape[0]))
        for c in cols.unique().tolist():
            sel = cols == c
            boxes[sel] = self._refiners[names[c]].predict(feats[rows[sel]], proposals[rows[sel]], image_size=size)
        return DetectionResult(boxes, cand_scores.float(), [names[c] for c in cols.tolist()])

    def _stacked_scorer(self) -> StackedScorer:
        current = list(self._classifiers.values())
        dtype = resolve_dtype(self.config.score_dtype)
        if (self._scorer is None or self._scorer.dtype != dtype or len(current) != len(self._scorer_for)
                or any(a is not b for a, b in zip(current, self._scorer_for))):
            self._scorer, self._scorer_for = StackedScorer(current, dtype=dtype), current
        return self._scorer

    # -- persistence -----------------------------------------------------------------------------------
    def save_model(self, path: str | os.PathLike[str]) -> None:
        """Save classifiers and refiners (not the dataset) atomically."""
        atomic_save({
            "format": _MODEL_KIND, "version": MODEL_VERSION, "feature_dim": self.feature_dim,
            "classes": self.classes,
            "classifiers": {n: c.state_dict() for n, c in self._classifiers.items()},
            "refiners": {n: r.state_dict() for n, r in self._refiners.items()},
            "meta": dict(self.meta),
        }, path)

    def load_model(self, path: str | os.PathLike[str]) -> None:
        """Replace classifiers and refiners with those in a file (the dataset is kept)."""
        payload = load_checked(path, _MODEL_KIND, MODEL_VERSION)
        self._check_feature_dim(payload, path)
        try:
            classes = [str(n) for n in payload["classes"]]  # type: ignore[attr-defined]
            classifiers, refiners = {}, {}
            for n in classes:
                clf = Falkon(GaussianKernel(self.config.minibootstrap.falkon.sigma), 1.0)
                clf.load_state_dict(payload["classifiers"][n])  # type: ignore[index]
                ref = BoxRefiner(self.config.refiner)
                ref.load_state_dict(payload["refiners"][n])  # type: ignore[index]
                if clf.centres_.shape[1] != self.feature_dim or ref.weights.shape[0] != self.feature_dim + 1:  # type: ignore[union-attr]
                    raise ValueError(f"class {n!r} has the wrong feature dimension")
                classifiers[n], refiners[n] = clf, ref
        except (KeyError, TypeError, ValueError, AttributeError, IndexError, RuntimeError) as exc:
            raise FileError(path, f"corrupted model file ({type(exc).__name__}: {short(exc)})") from exc
        self._classifiers, self._refiners = classifiers, refiners
        meta = payload.get("meta", {})
        self.meta = {str(k): str(v) for k, v in meta.items()} if isinstance(meta, dict) else {}

    def save_dataset(self, path: str | os.PathLike[str]) -> None:
        """Save the stored frames (proposals, features, labels) atomically."""
        atomic_save({"format": _DATASET_KIND, "version": DATASET_VERSION, **self.dataset.state_dict()}, path)

    def load_dataset(self, path: str | os.PathLike[str]) -> None:
        """Replace the stored dataset (models are kept; call ``retrain`` to train from it)."""
        payload = load_checked(path, _DATASET_KIND, DATASET_VERSION)
        self._check_feature_dim(payload, path)
        dataset = DetectionDataset(self.feature_dim)
        try:
            dataset.load_state_dict(payload)
        except (KeyError, TypeError, ValueError, AttributeError, IndexError, RuntimeError) as exc:
            raise FileError(path, f"corrupted dataset file ({type(exc).__name__}: {short(exc)})") from exc
        self.dataset = dataset

    def _check_feature_dim(self, payload: dict[str, object], path: str | os.PathLike[str]) -> None:
        if payload.get("feature_dim") != self.feature_dim:
            raise FileError(path, f"holds features of dimension {payload.get('feature_dim')!r}, "
                                  f"but the extractor gives {self.feature_dim}")


def _accepts_keyword(fn: Any, name: str) -> bool:
    try:
        params = inspect.signature(fn).parameters.values()
    except (TypeError, ValueError):
        return False
    return any(p.name == name or p.kind is inspect.Parameter.VAR_KEYWORD for p in params)


def _prepend_nearest_proposal_features(
    outputs: list[tuple[torch.Tensor, torch.Tensor]], boxes: list[torch.Tensor]
) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Fallback for extractors without ``boxes=``: give each GT box the features of the proposal that
    overlaps it most, and put the GT boxes first, as the protocol's ``boxes`` argument would."""
    result = []
    for (props, feats), gt in zip(outputs, boxes):
        if gt.shape[0] == 0:
            result.append((props, feats))
            continue
        if props.shape[0] == 0:
            raise ValueError("the extractor gave no proposal, so GT features cannot be approximated")
        nearest = box_iou(gt.float(), props.float()).argmax(dim=1)  # [G]
        result.append((torch.cat([gt.float(), props.float()]), torch.cat([feats[nearest], feats])))
    return result
