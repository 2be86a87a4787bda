"""Feature normalisation of R-CNN / Maiettini et al.: ``f = (f - mu) * target_norm / mean_norm``.

``mu`` is the mean feature and ``mean_norm`` the mean Euclidean norm of the *centred* features of a
reference set (the pre-training set), so normalised reference features have mean norm
``target_norm`` (20): FALKON's sigma = 15 is relative to that scale.
"""

from __future__ import annotations

import torch

__all__ = ["FeatureNormalizer"]


class FeatureNormalizer:
    """Centre and rescale features.

    Args:
        target_norm: mean norm of the normalised reference features (20 in the authors' code).
    """

    def __init__(self, target_norm: float = 20.0) -> None:
        if not target_norm > 0:
            raise ValueError(f"target_norm is expected to be > 0, got {target_norm!r}")
        self.target_norm = float(target_norm)
        self.mean: torch.Tensor | None = None  # [D] float32
        self.mean_norm: float | None = None

    @property
    def fitted(self) -> bool:
        return self.mean is not None

    @property
    def feature_dim(self) -> int:
        if self.mean is None:
            raise RuntimeError("FeatureNormalizer is not fitted")
        return int(self.mean.shape[0])

    def fit(self, features: torch.Tensor) -> FeatureNormalizer:
        """Compute the statistics from features Tensor[N, D] (N >= 1). Returns self."""
        if not isinstance(features, torch.Tensor) or features.ndim != 2 or features.shape[0] == 0:
            raise ValueError("features are expected to be a tensor [N, D] with N >= 1, "
                             f"got {getattr(features, 'shape', features)}")
        f = features.to(torch.float64)
        mean = f.mean(dim=0)
        mean_norm = float(torch.linalg.vector_norm(f - mean, dim=1).mean())
        if not mean_norm > 0:
            raise ValueError("features are all identical: their mean norm after centring is 0")
        self.mean, self.mean_norm = mean.to(torch.float32), mean_norm
        return self

    def __call__(self, features: torch.Tensor, inplace: bool = False) -> torch.Tensor:
        """Normalise Tensor[N, D] -> Tensor[N, D] (dtype and device of the input; N may be 0).

        ``inplace=True`` overwrites ``features`` (no temporary: large batches are memory-bound).
        """
        if self.mean is None or self.mean_norm is None:
            raise RuntimeError("FeatureNormalizer is not fitted")
        if features.ndim != 2 or features.shape[1] != self.mean.shape[0]:
            raise ValueError(f"features are expected to be [N, {self.mean.shape[0]}], got {tuple(features.shape)}")
        mean = self.mean.to(dtype=features.dtype, device=features.device)
        out = features if inplace else features.clone()
        return out.sub_(mean).mul_(self.target_norm / self.mean_norm)

    def state_dict(self) -> dict[str, object]:
        if self.mean is None:
            raise RuntimeError("FeatureNormalizer is not fitted")
        return {"mean": self.mean.clone(), "mean_norm": self.mean_norm, "target_norm": self.target_norm}

    def load_state_dict(self, state: dict[str, object]) -> None:
        try:
            mean, mean_norm, target = state["mean"], float(state["mean_norm"]), float(state["target_norm"])  # type: ignore[arg-type]
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"invalid FeatureNormalizer state: {exc!r}") from exc
        if not isinstance(mean, torch.Tensor) or mean.ndim != 1 or not mean_norm > 0 or not target > 0:
            raise ValueError("invalid FeatureNormalizer state: mean [D] and positive norms are expected")
        self.mean, self.mean_norm, self.target_norm = mean.to(torch.float32), mean_norm, target
