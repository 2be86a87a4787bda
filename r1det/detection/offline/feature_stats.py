"""Pre-training feature statistics, as the on-line stage's normaliser.

The normalisation itself (``f' = (f - mu) * 20 / mean_norm``) is
:class:`r1det.detection.offline.normalization.FeatureNormalizer`; this subclass only adds the ``mu`` name of the
extractor protocol and construction from stored statistics.
"""

from __future__ import annotations

from torch import Tensor

from r1det.detection.offline.normalization import FeatureNormalizer


class PretrainNormalizer(FeatureNormalizer):
    """A fitted FeatureNormalizer; ``mu`` (Tensor[D]) is the mean feature, ``mean_norm`` the mean norm of
    the centred pre-training RoI features."""

    @property
    def mu(self) -> Tensor:
        if self.mean is None:
            raise RuntimeError("FeatureNormalizer is not fitted")
        return self.mean

    @classmethod
    def from_features(cls, features: Tensor) -> PretrainNormalizer:
        """Fit on Tensor[N, D] features."""
        return cls().fit(features)  # type: ignore[return-value]

    @classmethod
    def from_stats(cls, mu: Tensor, mean_norm: float) -> PretrainNormalizer:
        """Rebuild from stored statistics (mu Tensor[D], mean_norm > 0)."""
        n = cls()
        n.load_state_dict({"mean": mu.float(), "mean_norm": float(mean_norm), "target_norm": n.target_norm})
        return n
