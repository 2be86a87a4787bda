"""Configuration of the on-line learning stage of the detector (DESIGN.md §5).

Options are grouped by concern, one frozen dataclass each, and every component receives only its
own slice (``FalkonOptions`` for the solver, ``FalkonConfig`` for the classifier, ...). Local
overrides use :func:`dataclasses.replace`. Defaults are the authors' values from DESIGN.md §5.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

#: Names a matrix-product dtype option accepts (resolved by :func:`r1det.detection.precision.resolve_dtype`).
DTYPE_CHOICES = ("auto", "float32", "bfloat16", "int8")

__all__ = [
    "FalkonOptions",
    "FalkonConfig",
    "MinibootstrapConfig",
    "RefinerConfig",
    "OnlineDetectorConfig",
]


def _check_positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} is expected to be a finite number > 0, got {value!r}")


def _check_positive_int(name: str, value: int) -> None:
    if not (isinstance(value, int) and not isinstance(value, bool) and value > 0):
        raise ValueError(f"{name} is expected to be an integer > 0, got {value!r}")


@dataclass(frozen=True)
class FalkonOptions:
    """Numerical options of the FALKON solver (not of the model).

    Attributes:
        cg_tolerance: CG stops when every column's residual norm is below
            ``cg_tolerance * |b|`` (relative to the right-hand side).
        block_rows: rows of ``K_nM`` computed at once; the streamed memory is ``block_rows * M``.
        kernel_cache_bytes: if ``n * M * itemsize`` fits in this many bytes, ``K_nM`` is computed
            once (block-wise) and kept for all CG iterations; otherwise it is recomputed block-wise
            at each iteration, so memory stays O(M^2 + block_rows * M). 0 always streams.
        pc_epsilon_32: diagonal jitter (times M) added to ``K_MM`` before its Cholesky, float32.
        pc_epsilon_64: the same for float64.
    """

    cg_tolerance: float = 1e-7
    block_rows: int = 4096
    kernel_cache_bytes: int = 512 * 1024 * 1024
    pc_epsilon_32: float = 1e-5
    pc_epsilon_64: float = 1e-13

    def __post_init__(self) -> None:
        _check_positive("cg_tolerance", self.cg_tolerance)
        _check_positive_int("block_rows", self.block_rows)
        if not isinstance(self.kernel_cache_bytes, int) or self.kernel_cache_bytes < 0:
            raise ValueError(f"kernel_cache_bytes is expected to be an integer >= 0, got {self.kernel_cache_bytes!r}")
        _check_positive("pc_epsilon_32", self.pc_epsilon_32)
        _check_positive("pc_epsilon_64", self.pc_epsilon_64)

    def pc_epsilon(self, is_float64: bool) -> float:
        """Jitter for the given precision."""
        return self.pc_epsilon_64 if is_float64 else self.pc_epsilon_32


@dataclass(frozen=True)
class FalkonConfig:
    """One FALKON binary classifier.

    Attributes:
        sigma: Gaussian kernel width, in units of the normalised features (their mean norm is 20).
        penalty: ridge penalty lambda.
        n_centres: Nyström centres M (half positives, half negatives in the detector). 500 instead of the
            authors' 1500: on the detector benchmark (150 frames per object) it scored 0.849 / 0.892 mAP
            (hand-held / table-top) against 0.846 / 0.886, trained a class in 0.40 s instead of 0.67 s and
            costs a third at test time (docs/online_detection.md).
        max_iter: maximum conjugate-gradient iterations.
        options: solver numerics.
    """

    sigma: float = 15.0
    penalty: float = 1e-3
    n_centres: int = 500
    max_iter: int = 150
    options: FalkonOptions = field(default_factory=FalkonOptions)

    def __post_init__(self) -> None:
        _check_positive("sigma", self.sigma)
        _check_positive("penalty", self.penalty)
        _check_positive_int("n_centres", self.n_centres)
        _check_positive_int("max_iter", self.max_iter)


@dataclass(frozen=True)
class MinibootstrapConfig:
    """Minibootstrap hard-negative mining for one class (Maiettini et al. 2019).

    Attributes:
        n_batches: number of negative batches.
        batch_size: negatives per batch.
        hard_threshold: a negative of a new batch scoring above this joins the cache (hard).
        easy_threshold: a cached negative scoring below this is evicted (easy).
        negative_iou: a proposal is a negative when its IoU with every GT of the class is below this.
        positive_iou: a proposal whose IoU with a GT box of the class is at least this is a positive beside the
            GT boxes themselves (Fast R-CNN's foreground rule, 0.5); 1.0 turns it off: GT boxes only, as R-CNN's
            SVMs and DESIGN §5 (docs/online_detection.md has the measurement that changed it).
        positives_per_box: at most this many of those proposals per GT box, drawn at random (seeded), so that
            the training set, and the time to add a class, stays bounded.
        falkon: the classifier trained at each step.
        seed: seed of batch shuffling and centre sampling.
    """

    n_batches: int = 10
    batch_size: int = 2000
    hard_threshold: float = -0.7
    easy_threshold: float = -0.9
    negative_iou: float = 0.3
    positive_iou: float = 0.5
    positives_per_box: int = 4
    falkon: FalkonConfig = field(default_factory=FalkonConfig)
    seed: int = 0

    def __post_init__(self) -> None:
        _check_positive_int("n_batches", self.n_batches)
        _check_positive_int("batch_size", self.batch_size)
        if not self.easy_threshold <= self.hard_threshold:
            raise ValueError(
                f"easy_threshold ({self.easy_threshold}) is expected to be <= hard_threshold ({self.hard_threshold})"
            )
        if not 0.0 < self.negative_iou <= 1.0:
            raise ValueError(f"negative_iou is expected in (0, 1], got {self.negative_iou!r}")
        _check_positive_int("positives_per_box", self.positives_per_box)
        if not self.negative_iou <= self.positive_iou <= 1.0:
            raise ValueError(f"positive_iou is expected in [negative_iou, 1], got {self.positive_iou!r}")


@dataclass(frozen=True)
class RefinerConfig:
    """RLS bounding-box refiner of one class.

    Attributes:
        positive_iou: proposals with IoU >= this with a GT box are regression samples (plus the GT).
        penalty: ridge penalty lambda of the regression.
        min_samples: fewer samples than this (after adding the GT) raise ValueError.
    """

    positive_iou: float = 0.6
    penalty: float = 1000.0
    min_samples: int = 1

    def __post_init__(self) -> None:
        if not 0.0 < self.positive_iou <= 1.0:
            raise ValueError(f"positive_iou is expected in (0, 1], got {self.positive_iou!r}")
        _check_positive("penalty", self.penalty)
        _check_positive_int("min_samples", self.min_samples)


@dataclass(frozen=True)
class OnlineDetectorConfig:
    """The on-line detector: training and test-time post-processing.

    Attributes:
        minibootstrap: classifier training.
        refiner: box refinement.
        score_threshold: detections need a score above this.
        nms_iou: per-class NMS IoU threshold.
        class_nms_iou: after per-class NMS, a detection is dropped when a higher-scoring detection of another
            class overlaps it by more than this IoU (class-agnostic NMS; 1.0 turns it off). FALKON's one-vs-all
            scores do not compete the way a softmax does, so without it an object also shows up as each class it
            resembles.
        max_detections: detections kept per image after NMS, best first.
        refine_extra_batches: extra Minibootstrap batches when ``refine`` retrains a class.
        confirm_self_labels: ``refine`` trains on a self-labelled (partial) frame's boxes only of classes a
            full frame of the same update names (``dataset.confirmed_self_labels``); False: on all of them.
        extract_batch_size: images given to the extractor per call.
        storage_dtype: dtype of cached features ("float16" halves the dataset's memory; classifiers
            are always trained in float32).
        score_dtype: dtype of the test-time kernel product of all classifiers ("auto": bfloat16 where the
            CPU has AMX, int8 otherwise; "float32" exact; see ``stacked_scorer.py`` and
            ``r1det.detection.precision``).
    """

    minibootstrap: MinibootstrapConfig = field(default_factory=MinibootstrapConfig)
    refiner: RefinerConfig = field(default_factory=RefinerConfig)
    score_threshold: float = 0.0
    nms_iou: float = 0.3
    class_nms_iou: float = 1.0
    max_detections: int = 100
    refine_extra_batches: int = 5
    confirm_self_labels: bool = True
    extract_batch_size: int = 8
    storage_dtype: str = "float16"
    score_dtype: str = "auto"

    def __post_init__(self) -> None:
        if not math.isfinite(self.score_threshold):
            raise ValueError(f"score_threshold is expected to be finite, got {self.score_threshold!r}")
        if not 0.0 < self.nms_iou <= 1.0:
            raise ValueError(f"nms_iou is expected in (0, 1], got {self.nms_iou!r}")
        if not 0.0 < self.class_nms_iou <= 1.0:
            raise ValueError(f"class_nms_iou is expected in (0, 1], got {self.class_nms_iou!r}")
        _check_positive_int("max_detections", self.max_detections)
        if not isinstance(self.refine_extra_batches, int) or self.refine_extra_batches < 0:
            raise ValueError("refine_extra_batches is expected to be an integer >= 0, "
                             f"got {self.refine_extra_batches!r}")
        if not isinstance(self.confirm_self_labels, bool):
            raise ValueError(f"confirm_self_labels is expected to be true or false, got {self.confirm_self_labels!r}")
        _check_positive_int("extract_batch_size", self.extract_batch_size)
        if self.storage_dtype not in ("float16", "float32"):
            raise ValueError(f"storage_dtype is expected to be 'float16' or 'float32', got {self.storage_dtype!r}")
        if self.score_dtype not in DTYPE_CHOICES:
            raise ValueError(f"score_dtype is expected to be one of {DTYPE_CHOICES}, got {self.score_dtype!r}")
