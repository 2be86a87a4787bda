"""All classes' FALKON classifiers scored in one kernel product.

Scoring C classifiers one by one costs C small ``[R, D] x [D, M_c]`` matrix products; stacking their
centres into one ``[sum M_c, D]`` matrix turns them into one large product (which BLAS runs much closer
to peak on a CPU) followed by a ``[R, sum M_c] x [sum M_c, C]`` product with a block-diagonal matrix of
the classifiers' coefficients. The result equals ``torch.stack([clf.predict(X) for clf in classifiers], 1)``
up to float round-off (tested).

With ``dtype=torch.bfloat16`` the ``X . C^T`` product (nearly all the work) runs on bfloat16 copies with
the squared norms kept in float32: 3-4x faster where the CPU has bfloat16 matrix units (AMX), at a
cost measured as at most 0.007 mAP on the detector benchmark (docs/online_detection.md). With
``dtype=torch.qint8`` it runs as a dynamic int8 product (centres quantised once per row, X per call;
``r1det.detection.precision``), about 4x faster than float32 on an AVX2 CPU without bfloat16 units.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from r1det.detection.online.falkon import Falkon, GaussianKernel
from r1det.detection.precision import int8_matmul_by


class StackedScorer:
    """Scores of single-output Gaussian-kernel FALKON classifiers sharing one ``sigma``.

    Args:
        classifiers: fitted ``Falkon`` objects, one per class, in class order.
        block_rows: rows of X scored at once (bounds the ``[block, sum M_c]`` kernel block).
        dtype: dtype of the ``X . C^T`` product (float32, bfloat16 or qint8).
    Raises:
        ValueError: if the list is empty, a classifier is not fitted or has several outputs, or the
            kernel widths or feature dimensions differ.
    """

    def __init__(self, classifiers: Sequence[Falkon], block_rows: int = 1024,
                 dtype: torch.dtype = torch.float32) -> None:
        if not classifiers:
            raise ValueError("StackedScorer needs at least one classifier")
        sigmas = {c.kernel.sigma for c in classifiers}
        if len(sigmas) != 1:
            raise ValueError(f"classifiers must share one kernel width to be stacked, got sigmas {sorted(sigmas)}")
        centres, blocks = [], []
        for i, clf in enumerate(classifiers):
            if clf.centres_ is None or clf.alpha_ is None:
                raise ValueError(f"classifier {i} is not fitted")
            if clf.alpha_.shape[1] != 1:
                raise ValueError(f"classifier {i} has {clf.alpha_.shape[1]} outputs; one is expected")
            centres.append(clf.centres_.float())
            blocks.append(clf.alpha_.float())
        dims = {c.shape[1] for c in centres}
        if len(dims) != 1:
            raise ValueError(f"classifiers have different feature dimensions {sorted(dims)}")
        self.kernel = GaussianKernel(sigmas.pop(), block_rows)
        self.centres = torch.cat(centres).contiguous()  # [sum M_c, D]
        self.sq_centres = (self.centres * self.centres).sum(dim=1)  # [sum M_c]
        self.coefficients = torch.block_diag(*blocks)  # [sum M_c, C]
        if dtype not in (torch.float32, torch.bfloat16, torch.qint8):
            raise ValueError(f"dtype must be float32, bfloat16 or qint8, got {dtype}")
        self.dtype = dtype
        self._centres_low = self.centres.to(dtype) if dtype == torch.bfloat16 else None
        self._by_centres = int8_matmul_by(self.centres) if dtype == torch.qint8 else None  # X -> X . C^T

    @property
    def n_classes(self) -> int:
        return int(self.coefficients.shape[1])

    @torch.no_grad()
    def __call__(self, X: torch.Tensor) -> torch.Tensor:
        """Scores Tensor[R, C] of features X Tensor[R, D] (normalised as at training)."""
        X = X.float()
        out = torch.empty(X.shape[0], self.n_classes)
        for start in range(0, X.shape[0], self.kernel.block_rows):
            block = X[start : start + self.kernel.block_rows]
            out[start : start + block.shape[0]] = self._kernel(block) @ self.coefficients
        return out

    def _kernel(self, X: torch.Tensor) -> torch.Tensor:
        if self._by_centres is not None:
            product = self._by_centres(X)  # [R, sum M_c] float32, from int8
        elif self._centres_low is not None:
            product = (X.to(self.dtype) @ self._centres_low.T).float()
        else:
            return self.kernel(X, self.centres, sq2=self.sq_centres)
        gamma = 0.5 / (self.kernel.sigma * self.kernel.sigma)
        K = product.mul_(2.0 * gamma)  # [R, sum M_c]
        K.add_((-gamma * (X * X).sum(dim=1))[:, None]).add_((-gamma * self.sq_centres)[None, :]).clamp_(max=0.0)
        return K.exp_()
