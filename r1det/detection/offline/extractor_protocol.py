"""What the on-line detector needs from the off-line stage (backbone + RPN + RoI feature head).

The off-line extractor (class ``FeatureExtractor`` in ``r1det/detection/offline/extractor.py``) implements
this protocol, ``ProposalFeatures``; the on-line detector (``online/detector.py``) only talks to it through
these members, so tests can inject a small one.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal, Protocol, runtime_checkable

import numpy as np
import torch

from r1det.detection.offline.normalization import FeatureNormalizer

__all__ = ["ProposalFeatures"]


@runtime_checkable
class ProposalFeatures(Protocol):
    """Region proposals and their RoI features.

    Attributes:
        feature_dim: D, the length of one RoI feature.
        normalizer: the fitted normalisation of the pre-training features, or None. The extractor
            returns *raw* features; the detector applies ``normalizer`` (when not None) before
            training and classification.
    """

    @property
    def feature_dim(self) -> int: ...

    @property
    def normalizer(self) -> FeatureNormalizer | None: ...

    def extract(
        self,
        images: Sequence[np.ndarray],
        mode: Literal["train", "test"] = "test",
        boxes: Sequence[torch.Tensor] | None = None,
    ) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Proposals and features of each image.

        Args:
            images: uint8 arrays [H, W, 3] (RGB).
            mode: "train" (e.g. 500 proposals per image) or "test" (e.g. 300).
            boxes: optional, one Tensor[G_i, 4] (xyxy pixels) per image: boxes whose features are
                wanted too (the ground truth, whose features are the classifier's positives). When
                given, the first G_i rows of image i's output are these boxes, unchanged and in order,
                followed by the RPN proposals (as Faster R-CNN appends GT boxes to its proposals).
        Returns:
            one ``(proposals float32 Tensor[R, 4] xyxy pixels, features float32 Tensor[R, D])`` per
            image, on the CPU.
        """
        ...
