"""Feature extractor of the on-line stage: frozen backbone -> neck -> RPN -> MultiScaleRoIAlign -> TwoMLPHead.

``FeatureExtractor.extract(images, mode)`` returns, per image, the proposals and their fc7 features: the
input of the FALKON classifiers and the RLS refiner. Features are returned raw; ``extractor.normalizer``
holds the pre-training statistics the on-line stage applies.
"""

from __future__ import annotations

import copy
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from r1det.detection.offline.backbone import EfficientNetLite0Backbone, images_to_tensor
from r1det.detection.offline.feature_stats import PretrainNormalizer
from r1det.detection.offline.stage import OfflineStage, padded_size
from r1det.detection.offline.weights import load_stage
from r1det.detection.precision import int8_copy, resolve_dtype

WEIGHTS_FILENAME = "offline_stage.pt"
MODES = ("train", "test")


def shipped_weights_path() -> Path:
    """Where the shipped weights are: the ``models/`` data folder (``r1det/_data/models`` in an installed
    wheel, the repository's top-level ``models/`` in a checkout; see :mod:`r1det.resources`).
    Raises FileNotFoundError saying where it looked."""
    from r1det.resources import data_path

    try:
        path = data_path("models") / WEIGHTS_FILENAME
    except FileNotFoundError as e:
        raise FileNotFoundError(f"{e}; run `r1det pretrain --out models` "
                                "to create the off-line stage weights") from None
    if not path.is_file():
        raise FileNotFoundError(f"shipped off-line stage weights not found at {path}; "
                                "run `r1det pretrain --out models` to create them")
    return path


@dataclass(frozen=True)
class ExtractorConfig:
    """Feature extraction settings.

    train_proposals / test_proposals: RoIs per image in each mode: 500 (the authors' value) / 100 (the
        authors' 300 cost a third of the frame rate for no mAP on the benchmark: docs/online_detection.md).
    pre_nms_top_n: RPN proposals kept per pyramid level before NMS (the stage was trained with 2000;
        500 cuts the RPN's time from 31 to 8 ms at 320x240 for the same mAP; see docs/online_detection.md).
    head_dtype: dtype of the fc6/fc7 matrix products. "bfloat16" runs a bfloat16 copy of them, about 2-4x
        faster where the CPU has bfloat16 matrix units (AVX512-BF16 / AMX), relative error about 2e-3;
        "int8" a dynamic int8 copy (fbgemm), about 2x faster on an AVX2 CPU, relative error about 1e-2;
        "auto" picks bfloat16 when the CPU has AMX, int8 otherwise, also on AVX512-BF16 CPUs, where int8
        measured faster (``r1det.detection.precision``).
        The same dtype serves training and test frames, so the classifiers see the features they are
        scored on.
    fuse_backbone: run a copy of the frozen backbone with BatchNorm folded into the convolutions, in
        channels_last layout (the same features to ~1e-6, a quarter faster on CPU; see
        ``EfficientNetLite0Backbone.fused_for_inference``).
    batch_size: images per backbone batch.
    min_size / max_size: images are resized (aspect kept) by ``min(min_size / short side, max_size / long
        side)`` before the backbone, as torchvision's GeneralizedRCNNTransform does, so a camera of another
        resolution shows objects at the scale the stage was pre-trained on (the simulator's 320x240, where
        the factor is 1 and nothing is resized). Boxes in and proposals out stay in the caller's pixels.
    """

    train_proposals: int = 500
    test_proposals: int = 100
    pre_nms_top_n: int = 500
    head_dtype: str = "auto"
    fuse_backbone: bool = True
    batch_size: int = 8
    min_size: int = 240
    max_size: int = 320

    def __post_init__(self) -> None:
        if min(self.train_proposals, self.test_proposals, self.batch_size, self.pre_nms_top_n) <= 0:
            raise ValueError("train_proposals, test_proposals, pre_nms_top_n and batch_size must be positive")
        if not 0 < self.min_size <= self.max_size:
            raise ValueError(f"need 0 < min_size <= max_size, got {self.min_size} and {self.max_size}")
        resolve_dtype(self.head_dtype)  # raises ValueError for an unknown name


class FeatureExtractor:
    """Region proposals + RoI features of images.

    Args:
        stage: trained neck + RPN + RoI head (eval mode is enforced, and its RPN's pre-NMS count is set to
            ``config.pre_nms_top_n``: the stage object is shared, not copied).
        normalizer: pre-training feature statistics.
        backbone: the frozen trunk; built from the packaged ImageNet weights when None.
    """

    def __init__(self, stage: OfflineStage, normalizer: PretrainNormalizer,
                 backbone: EfficientNetLite0Backbone | None = None,
                 config: ExtractorConfig = ExtractorConfig()) -> None:
        if normalizer.feature_dim != stage.feature_dim:
            raise ValueError(f"normalizer dim {normalizer.feature_dim} != stage feature dim {stage.feature_dim}")
        limit = stage.rpn._post_nms_top_n["testing"]
        if max(config.train_proposals, config.test_proposals) > limit:
            raise ValueError(f"the stage's RPN keeps at most {limit} proposals per image in eval mode")
        self.stage = stage.eval()
        # the extractor always runs the RPN in eval mode (train mode only differs in how many it keeps)
        self.stage.rpn._pre_nms_top_n = {"training": config.pre_nms_top_n, "testing": config.pre_nms_top_n}
        self.head_dtype = resolve_dtype(config.head_dtype)
        # fc6/fc7 cast to bfloat16 (or quantised to int8) once, here. Autocast would cast them again on every
        # call: its cast cache keeps only weights that require grad, and these are frozen (the 1024 x 6272 fc6
        # alone cost 5-10 ms of copying per frame). The copy is taken now: build the extractor after the stage
        # is trained.
        self.head: nn.Module | None = None
        if self.head_dtype == torch.bfloat16:
            self.head = copy.deepcopy(stage.roi_heads.box_head).to(torch.bfloat16)
        elif self.head_dtype == torch.qint8:
            self.head = int8_copy(stage.roi_heads.box_head)
        self.normalizer = normalizer
        backbone = backbone if backbone is not None else EfficientNetLite0Backbone(stage.frozen_levels)
        self.backbone = backbone.fused_for_inference() if config.fuse_backbone else backbone
        # the stage's tuned trunk blocks, if any, fused as the frozen trunk is (the stage's own copy trains)
        self.tail = stage.trunk_tail.fused() if config.fuse_backbone and stage.trunk_tail is not None else None
        self.config = config

    @classmethod
    def from_weights(cls, path: Path | None = None, config: ExtractorConfig = ExtractorConfig()) -> FeatureExtractor:
        """Load ``path`` (default: the shipped weights, see :func:`shipped_weights_path`)."""
        loaded = load_stage(Path(path) if path is not None else shipped_weights_path())
        return cls(loaded.stage, loaded.normalizer, config=config)

    @property
    def feature_dim(self) -> int:
        return self.stage.feature_dim

    @property
    def classes(self) -> list[str]:
        """Pre-training instance names of the stage's box predictor."""
        return self.stage.classes

    @torch.no_grad()
    def trunk(self, images: list[np.ndarray]) -> tuple[OrderedDict[str, Tensor], list[tuple[int, int]]]:
        """Frozen trunk features of same-sized images, padded to the stage's size_divisible (the levels of
        ``stage.frozen_levels``: the stage computes its tuned ones).

        Returns: ({level: Tensor[B, C, h, w]}, B (H, W) sizes in pixels).
        """
        x = images_to_tensor(images)  # [B, 3, H, W]
        h, w = x.shape[-2:]
        ph, pw = padded_size(h, w, self.stage.config.size_divisible)
        x = F.pad(x, (0, pw - w, 0, ph - h))  # 0 = mid-grey after normalisation
        if self.config.fuse_backbone:
            x = x.contiguous(memory_format=torch.channels_last)
        return self.backbone(x), [(int(h), int(w))] * x.shape[0]

    @torch.no_grad()
    def extract_from_trunk(self, trunk: OrderedDict[str, Tensor], image_sizes: list[tuple[int, int]],
                           mode: str = "test", boxes: Sequence[Tensor] | None = None) -> list[tuple[Tensor, Tensor]]:
        """As :meth:`extract`, from precomputed trunk features (used by pre-training's cache)."""
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        top_n = self.config.train_proposals if mode == "train" else self.config.test_proposals
        feats, proposals = self.stage.propose(trunk, image_sizes, tail=self.tail)
        proposals = [p[:top_n] for p in proposals]  # sorted by objectness: the best top_n
        if boxes is not None:
            # the caller's boxes first, unchanged, as Faster R-CNN appends the ground truth to its proposals
            proposals = [torch.cat([b.to(p), p]) for b, p in zip(boxes, proposals)]
        # RoIAlign runs in float32; fc6/fc7 in bfloat16 or int8 if enabled (self.head)
        features = self.stage.roi_features(feats, proposals, image_sizes, head=self.head)
        return [(p.float().contiguous(), f.float().contiguous()) for p, f in zip(proposals, features)]

    def extract(self, images: Sequence[np.ndarray], mode: str = "test",
                boxes: Sequence[Tensor] | None = None) -> list[tuple[Tensor, Tensor]]:
        """Proposals and features per image (the ``extractor_protocol.ProposalFeatures`` contract).

        Args:
            images: uint8 RGB arrays [H, W, 3] (sizes may differ between images).
            mode: "train" (500 proposals per image) or "test" (300).
            boxes: optional, per image Tensor[G_i, 4] xyxy pixels (e.g. the ground truth) whose features
                are wanted too; they come first in image i's output, unchanged and in order.
        Returns:
            list of (proposals float32 Tensor[R, 4] xyxy pixels inside the image, the RPN's sorted by
            decreasing objectness; features float32 Tensor[R, feature_dim] raw fc7), on the CPU.
        """
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        if not isinstance(images, Sequence) or isinstance(images, np.ndarray):
            raise ValueError("images is expected to be a list of uint8 arrays of shape [H, W, 3]")
        if boxes is not None:
            boxes = [_check_boxes(b, i) for i, b in enumerate(boxes)]
            if len(boxes) != len(images):
                raise ValueError(f"got {len(boxes)} box sets for {len(images)} images")
        out: list[tuple[Tensor, Tensor]] = []
        start = 0
        while start < len(images):
            # a batch of consecutive same-sized images
            end = start + 1
            while (end < len(images) and end - start < self.config.batch_size
                   and getattr(images[end], "shape", None) == getattr(images[start], "shape", None)):
                end += 1
            batch, factor = self._resized(list(images[start:end]))
            given = None if boxes is None else boxes[start:end]
            trunk, sizes = self.trunk(batch)
            scaled = given if given is None or factor is None else [b * factor for b in given]
            results = self.extract_from_trunk(trunk, sizes, mode, scaled)
            if factor is not None:  # back to the caller's pixels; the given boxes exactly as given
                h, w = images[start].shape[:2]
                results = [(_unscaled(p, factor, w, h, None if given is None else given[k]), f)
                           for k, (p, f) in enumerate(results)]
            out.extend(results)
            start = end
        return out

    def _resized(self, images: list[np.ndarray]) -> tuple[list[np.ndarray], Tensor | None]:
        """Same-sized images at the stage's scale (see ExtractorConfig.min_size) and the factor from the
        caller's pixels to theirs, Tensor[4] (x, y, x, y), or None where they are not resized."""
        h, w = images[0].shape[:2]
        scale = min(self.config.min_size / min(h, w), self.config.max_size / max(h, w))
        nw, nh = max(1, round(w * scale)), max(1, round(h * scale))
        if (nw, nh) == (w, h):
            return images, None
        # area averaging when shrinking (no aliasing), bilinear when enlarging
        interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
        return ([cv2.resize(np.ascontiguousarray(im), (nw, nh), interpolation=interp) for im in images],
                torch.tensor([nw / w, nh / h, nw / w, nh / h]))


def _unscaled(props: Tensor, factor: Tensor, width: int, height: int, given: Tensor | None) -> Tensor:
    """Proposals Tensor[R, 4] of a resized image in the original ``width`` x ``height`` pixels, the first
    rows replaced by the caller's ``given`` boxes Tensor[G, 4] (bit-exact, not scaled twice)."""
    out = props / factor
    out[:, 0::2] = out[:, 0::2].clamp(0, width)
    out[:, 1::2] = out[:, 1::2].clamp(0, height)
    if given is not None:
        out[: given.shape[0]] = given
    return out


def _check_boxes(b: Tensor, i: int) -> Tensor:
    if not isinstance(b, Tensor) or b.ndim != 2 or b.shape[1] != 4:
        raise ValueError(f"boxes[{i}] is expected to be Tensor[G, 4] xyxy pixels, got {getattr(b, 'shape', b)}")
    if not torch.isfinite(b).all():
        raise ValueError(f"boxes[{i}] has non-finite values")
    return b.float()
