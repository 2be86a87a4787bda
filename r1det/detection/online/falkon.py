"""FALKON: Nyström kernel ridge regression solved by preconditioned conjugate gradient.

Rudi, Carratino, Rosasco, "FALKON: An Optimal Large Scale Kernel Method", NeurIPS 2017, Algorithm 1.
The ``falkon`` library (Meanti et al. 2020) has no installable wheel (it compiles CUDA/KeOps
extensions at install time), so this is our own implementation in plain torch, with an API in the
style of that library: ``GaussianKernel``, ``FalkonPreconditioner``, ``conjugate_gradient`` and the
estimator ``Falkon``.

Problem. Given training points ``X [n, d]``, targets ``Y [n, t]`` and centres ``C [M, d]``, the
Nyström estimator ``f(x) = k(x, C) @ alpha`` minimises
``(1/n) |K_nM alpha - Y|^2 + lambda * alpha^T K_MM alpha``, i.e. it solves
``(K_nM^T K_nM + lambda * n * K_MM) alpha = K_nM^T Y``. FALKON solves it with CG on
``B^T H B beta = B^T K_nM^T Y / n`` (``H = K_nM^T K_nM / n + lambda K_MM``), ``alpha = B beta``, where
``B = T^-1 A^-1`` with ``T = chol(K_MM)`` and ``A = chol(T T^T / M + lambda I)`` (upper factors).

Everything runs on the device and in the dtype of the inputs (float32 or float64, CPU or CUDA).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch

from r1det.detection.online.config import FalkonOptions

__all__ = ["GaussianKernel", "FalkonPreconditioner", "CGResult", "conjugate_gradient", "Falkon"]


def _check_matrix(name: str, x: torch.Tensor) -> None:
    if not isinstance(x, torch.Tensor) or x.ndim != 2:
        raise ValueError(f"{name} is expected to be a 2d tensor [N, D], got {getattr(x, 'shape', type(x))}")
    if x.dtype not in (torch.float32, torch.float64):
        raise ValueError(f"{name} is expected to be float32 or float64, got {x.dtype}")


class GaussianKernel:
    """Gaussian (RBF) kernel ``k(x, y) = exp(-|x - y|^2 / (2 sigma^2))``.

    Squared distances use the expansion ``|x|^2 + |y|^2 - 2 x.y`` (one matmul, no ``cdist``), clamped
    at 0 against round-off.

    Args:
        sigma: kernel width (same units as the features), > 0.
        block_rows: rows of the first argument processed at once by ``mmv``/``dmmv``.
    """

    def __init__(self, sigma: float, block_rows: int = 4096) -> None:
        if not sigma > 0:
            raise ValueError(f"sigma is expected to be > 0, got {sigma!r}")
        if block_rows <= 0:
            raise ValueError(f"block_rows is expected to be > 0, got {block_rows!r}")
        self.sigma = float(sigma)
        self.block_rows = int(block_rows)

    def __call__(
        self,
        X1: torch.Tensor,
        X2: torch.Tensor,
        sq1: torch.Tensor | None = None,
        sq2: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Kernel matrix.

        Args:
            X1: Tensor[N, D]. X2: Tensor[M, D], same dtype and device.
            sq1, sq2: optional precomputed squared norms, Tensor[N] and Tensor[M].
        Returns:
            Tensor[N, M].
        """
        if sq1 is None:
            sq1 = (X1 * X1).sum(dim=1)
        if sq2 is None:
            sq2 = (X2 * X2).sum(dim=1)
        gamma = 0.5 / (self.sigma * self.sigma)
        # -gamma * (|x|^2 - 2 x.y + |y|^2) in one addmm and one add; clamp at 0 against round-off
        out = torch.addmm((-gamma * sq1)[:, None], X1, X2.T, beta=1.0, alpha=2.0 * gamma)  # [N, M]
        out.add_((-gamma * sq2)[None, :]).clamp_(max=0.0)
        return out.exp_()

    def _blocks(self, n: int) -> range:
        return range(0, n, self.block_rows)

    def mmv(self, X1: torch.Tensor, X2: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        """``K(X1, X2) @ v`` computed in row blocks of X1.

        Args:
            X1: Tensor[N, D]. X2: Tensor[M, D]. v: Tensor[M, T].
        Returns:
            Tensor[N, T]; peak extra memory ``block_rows * M``.
        """
        sq2 = (X2 * X2).sum(dim=1)
        out = torch.empty(X1.shape[0], v.shape[1], dtype=v.dtype, device=v.device)
        for start in self._blocks(X1.shape[0]):
            block = X1[start : start + self.block_rows]
            out[start : start + block.shape[0]] = self(block, X2, sq2=sq2) @ v
        return out

    def dmmv(
        self, X1: torch.Tensor, X2: torch.Tensor, v: torch.Tensor, w: torch.Tensor | None = None
    ) -> torch.Tensor:
        """``K(X1, X2)^T (K(X1, X2) @ v + w)`` computed in row blocks of X1.

        Args:
            X1: Tensor[N, D]. X2: Tensor[M, D]. v: Tensor[M, T]. w: Tensor[N, T] or None (zeros).
        Returns:
            Tensor[M, T].
        """
        sq2 = (X2 * X2).sum(dim=1)
        out = torch.zeros(X2.shape[0], v.shape[1], dtype=v.dtype, device=v.device)
        for start in self._blocks(X1.shape[0]):
            stop = min(start + self.block_rows, X1.shape[0])
            k = self(X1[start:stop], X2, sq2=sq2)  # [b, M]
            inner = k @ v
            if w is not None:
                inner += w[start:stop]
            out.addmm_(k.T, inner)
        return out


class FalkonPreconditioner:
    """Cholesky preconditioner of FALKON (Rudi et al. 2017, Algorithm 1).

    ``T`` is the upper Cholesky factor of ``K_MM + eps M I`` and ``A`` the upper factor of
    ``T T^T / M + lambda I``; ``apply(v) = T^-1 A^-1 v`` and ``apply_t(v) = A^-T T^-T v``.

    Args:
        penalty: lambda.
        kernel: the kernel.
        options: only ``pc_epsilon_*`` is used.
    """

    def __init__(self, penalty: float, kernel: GaussianKernel, options: FalkonOptions | None = None) -> None:
        self.penalty = float(penalty)
        self.kernel = kernel
        self.options = options or FalkonOptions()
        self._LT: torch.Tensor | None = None  # lower factor of K_MM + eps M I (= T^T)
        self._LA: torch.Tensor | None = None  # lower factor of T T^T / M + lambda I (= A^T)

    def init(self, centres: torch.Tensor, kmm: torch.Tensor | None = None) -> None:
        """Factorise from the centres C [M, D] (or a precomputed ``K_MM`` [M, M])."""
        _check_matrix("centres", centres)
        m = centres.shape[0]
        if kmm is None:
            kmm = self.kernel(centres, centres)
        eye = torch.eye(m, dtype=kmm.dtype, device=kmm.device)
        eps = self.options.pc_epsilon(kmm.dtype == torch.float64) * m
        self._LT = self._robust_cholesky(kmm + eps * eye)
        T = self._LT.T
        self._LA = self._robust_cholesky(T @ T.T / m + self.penalty * eye)

    @staticmethod
    def _robust_cholesky(mat: torch.Tensor) -> torch.Tensor:
        # K_MM is PSD but can be numerically singular (duplicate centres): retry with a growing
        # diagonal shift rather than fail, as falkon does with its epsilon.
        factor, info = torch.linalg.cholesky_ex(mat)
        shift = 1e-10 if mat.dtype == torch.float64 else 1e-6
        scale = float(mat.diagonal().abs().max().clamp(min=1.0))
        while int(info) != 0:
            if shift > 1.0:
                raise ValueError("Cholesky factorisation failed: the kernel matrix of the centres is not PSD")
            eye = torch.eye(mat.shape[0], dtype=mat.dtype, device=mat.device)
            factor, info = torch.linalg.cholesky_ex(mat + shift * scale * eye)
            shift *= 10.0
        return factor

    def _factors(self) -> tuple[torch.Tensor, torch.Tensor]:
        if self._LT is None or self._LA is None:
            raise RuntimeError("FalkonPreconditioner.init must be called first")
        return self._LT, self._LA

    def invA(self, v: torch.Tensor) -> torch.Tensor:
        """``A^-1 v``, v: Tensor[M, T]."""
        return torch.linalg.solve_triangular(self._factors()[1].T, v, upper=True)

    def invAt(self, v: torch.Tensor) -> torch.Tensor:
        """``A^-T v``."""
        return torch.linalg.solve_triangular(self._factors()[1], v, upper=False)

    def invT(self, v: torch.Tensor) -> torch.Tensor:
        """``T^-1 v``."""
        return torch.linalg.solve_triangular(self._factors()[0].T, v, upper=True)

    def invTt(self, v: torch.Tensor) -> torch.Tensor:
        """``T^-T v``."""
        return torch.linalg.solve_triangular(self._factors()[0], v, upper=False)

    def apply(self, v: torch.Tensor) -> torch.Tensor:
        """``B v = T^-1 A^-1 v``; v: Tensor[M, T] -> Tensor[M, T]."""
        return self.invT(self.invA(v))

    def apply_t(self, v: torch.Tensor) -> torch.Tensor:
        """``B^T v = A^-T T^-T v``; v: Tensor[M, T] -> Tensor[M, T]."""
        return self.invAt(self.invTt(v))


@dataclass(frozen=True)
class CGResult:
    """Solution of conjugate gradient: ``x`` Tensor[M, T], iterations run, final relative residuals [T]."""

    x: torch.Tensor
    iterations: int
    relative_residual: torch.Tensor


def conjugate_gradient(
    op: Callable[[torch.Tensor], torch.Tensor],
    b: torch.Tensor,
    max_iter: int,
    tolerance: float = 1e-7,
    x0: torch.Tensor | None = None,
) -> CGResult:
    """Conjugate gradient for ``op(x) = b`` with ``op`` symmetric positive definite.

    The columns of ``b`` are independent systems solved together (one step size per column).

    Args:
        op: linear operator, Tensor[M, T] -> Tensor[M, T].
        b: right-hand side Tensor[M, T].
        max_iter: at most this many iterations (>= 1).
        tolerance: stop when every column has ``|r| <= tolerance * |b|``.
        x0: initial guess (zeros if None).
    Returns:
        CGResult.
    """
    if b.ndim != 2:
        raise ValueError(f"b is expected to be a 2d tensor [M, T], got {tuple(b.shape)}")
    x = torch.zeros_like(b) if x0 is None else x0.clone()
    r = b - op(x) if x0 is not None else b.clone()
    b_norm = torch.linalg.vector_norm(b, dim=0).clamp(min=torch.finfo(b.dtype).tiny)
    p = r.clone()
    rs = (r * r).sum(dim=0)  # [T]
    iterations = 0
    for iterations in range(1, max_iter + 1):
        if bool((rs.sqrt() <= tolerance * b_norm).all()):
            iterations -= 1
            break
        ap = op(p)
        denom = (p * ap).sum(dim=0)
        step = torch.where(denom > 0, rs / denom.clamp(min=torch.finfo(b.dtype).tiny), torch.zeros_like(rs))
        x.addcmul_(p, step[None, :])
        r.addcmul_(ap, step[None, :], value=-1.0)
        rs_new = (r * r).sum(dim=0)
        p = r + p * (rs_new / rs.clamp(min=torch.finfo(b.dtype).tiny))[None, :]
        rs = rs_new
    return CGResult(x=x, iterations=iterations, relative_residual=rs.sqrt() / b_norm)


class Falkon:
    """FALKON estimator (Nyström kernel ridge regression).

    Args:
        kernel: a GaussianKernel.
        penalty: lambda > 0.
        centres: either the number M of centres, sampled uniformly without replacement from the
            training points (all of them when fewer than M), or the centres themselves, Tensor[M, D].
        maxiter: maximum CG iterations.
        options: solver numerics.
        seed: seed of the centre sampling.
    """

    def __init__(
        self,
        kernel: GaussianKernel,
        penalty: float,
        centres: int | torch.Tensor = 1500,
        maxiter: int = 150,
        options: FalkonOptions | None = None,
        seed: int = 0,
    ) -> None:
        if not penalty > 0:
            raise ValueError(f"penalty is expected to be > 0, got {penalty!r}")
        if isinstance(centres, int) and centres <= 0:
            raise ValueError(f"centres is expected to be a positive count or a Tensor[M, D], got {centres!r}")
        if isinstance(centres, torch.Tensor):
            _check_matrix("centres", centres)
        if maxiter <= 0:
            raise ValueError(f"maxiter is expected to be > 0, got {maxiter!r}")
        self.kernel = kernel
        self.penalty = float(penalty)
        self.centres_spec = centres
        self.maxiter = int(maxiter)
        self.options = options or FalkonOptions()
        self.seed = int(seed)
        self.centres_: torch.Tensor | None = None  # [M, D]
        self.alpha_: torch.Tensor | None = None  # [M, T]
        self.iterations_: int = 0
        # predictions on the training points, kept when K_nM was stored (None when streamed)
        self.fitted_values_: torch.Tensor | None = None
        self._single_output = False

    # -- fit: the recipe of Algorithm 1 ------------------------------------------------------------
    def fit(self, X: torch.Tensor, Y: torch.Tensor) -> Falkon:
        """Fit on X [n, d] and Y [n] or [n, t] (same dtype and device as X). Returns self."""
        _check_matrix("X", X)
        Y2 = self._as_targets(X, Y)
        centres = self._select_centres(X)
        knm_t_times = self._knm_operator(X, centres)  # v [M,t], w [n,t] -> K_nM^T (K_nM v + w)
        precond = FalkonPreconditioner(self.penalty, self.kernel, self.options)
        precond.init(centres)
        n = X.shape[0]

        def op(u: torch.Tensor) -> torch.Tensor:
            a_inv_u = precond.invA(u)
            knm_part = knm_t_times(precond.invT(a_inv_u), None) / n
            return precond.invAt(precond.invTt(knm_part) + self.penalty * a_inv_u)

        zeros_m = torch.zeros(centres.shape[0], Y2.shape[1], dtype=X.dtype, device=X.device)
        rhs = precond.apply_t(knm_t_times(zeros_m, Y2 / n))
        result = conjugate_gradient(op, rhs, self.maxiter, self.options.cg_tolerance)
        self.centres_ = centres
        self.alpha_ = precond.apply(result.x)
        self.iterations_ = result.iterations
        knm = getattr(knm_t_times, "knm", None)
        fitted = knm @ self.alpha_ if knm is not None else None
        self.fitted_values_ = None if fitted is None else (fitted[:, 0] if self._single_output else fitted)
        return self

    def _as_targets(self, X: torch.Tensor, Y: torch.Tensor) -> torch.Tensor:
        if not isinstance(Y, torch.Tensor) or Y.ndim not in (1, 2) or Y.shape[0] != X.shape[0]:
            raise ValueError(f"Y is expected to be a tensor [n] or [n, t] with n = {X.shape[0]}, "
                             f"got {getattr(Y, 'shape', Y)}")
        if X.shape[0] == 0:
            raise ValueError("X is expected to have at least one row, got 0")
        self._single_output = Y.ndim == 1
        return Y.reshape(X.shape[0], -1).to(dtype=X.dtype, device=X.device)

    def _select_centres(self, X: torch.Tensor) -> torch.Tensor:
        if isinstance(self.centres_spec, torch.Tensor):
            c = self.centres_spec
            if c.shape[1] != X.shape[1]:
                raise ValueError(f"centres are expected to have {X.shape[1]} columns, got {c.shape[1]}")
            return c.to(dtype=X.dtype, device=X.device)
        m = min(self.centres_spec, X.shape[0])
        gen = torch.Generator().manual_seed(self.seed)
        idx = torch.randperm(X.shape[0], generator=gen)[:m].to(X.device)
        return X.index_select(0, idx)

    def _knm_operator(
        self, X: torch.Tensor, centres: torch.Tensor
    ) -> Callable[[torch.Tensor, torch.Tensor | None], torch.Tensor]:
        """``(v, w) -> K_nM^T (K_nM v + w)``; K_nM stored if it fits the cache budget, else streamed."""
        n, m = X.shape[0], centres.shape[0]
        if n * m * X.element_size() > self.options.kernel_cache_bytes:
            kernel = GaussianKernel(self.kernel.sigma, self.options.block_rows)
            return lambda v, w: kernel.dmmv(X, centres, v, w)
        sq_c = (centres * centres).sum(dim=1)
        knm = torch.empty(n, m, dtype=X.dtype, device=X.device)
        for start in range(0, n, self.options.block_rows):
            stop = min(start + self.options.block_rows, n)
            knm[start:stop] = self.kernel(X[start:stop], centres, sq2=sq_c)

        def apply(v: torch.Tensor, w: torch.Tensor | None) -> torch.Tensor:
            inner = knm @ v
            if w is not None:
                inner += w
            return knm.T @ inner

        apply.knm = knm  # type: ignore[attr-defined]  # lets fit() return fitted values for free
        return apply

    # -- inference and state ------------------------------------------------------------------------
    def predict(self, X: torch.Tensor) -> torch.Tensor:
        """Predictions for X [N, d]: Tensor[N] if fitted on 1d targets, else Tensor[N, t]."""
        if self.centres_ is None or self.alpha_ is None:
            raise RuntimeError("Falkon.predict called before fit")
        _check_matrix("X", X)
        if X.shape[1] != self.centres_.shape[1]:
            raise ValueError(f"X is expected to have {self.centres_.shape[1]} columns, got {X.shape[1]}")
        centres = self.centres_.to(dtype=X.dtype, device=X.device)
        alpha = self.alpha_.to(dtype=X.dtype, device=X.device)
        kernel = GaussianKernel(self.kernel.sigma, self.options.block_rows)
        out = kernel.mmv(X, centres, alpha)
        return out[:, 0] if self._single_output else out

    def state_dict(self) -> dict[str, object]:
        """Plain tensors, numbers and bools only (safe for ``torch.load(weights_only=True)``)."""
        if self.centres_ is None or self.alpha_ is None:
            raise RuntimeError("Falkon.state_dict called before fit")
        return {
            "sigma": self.kernel.sigma,
            "penalty": self.penalty,
            "centres": self.centres_.detach().cpu(),
            "alpha": self.alpha_.detach().cpu(),
            "single_output": self._single_output,
            "iterations": self.iterations_,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from ``state_dict()``; raises ValueError if a key is missing or malformed."""
        try:
            centres, alpha = state["centres"], state["alpha"]
            sigma, penalty = float(state["sigma"]), float(state["penalty"])
            single = bool(state["single_output"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"invalid Falkon state: {exc!r}") from exc
        if (not (isinstance(centres, torch.Tensor) and isinstance(alpha, torch.Tensor))
                or centres.ndim != 2 or alpha.ndim != 2 or alpha.shape[0] != centres.shape[0]):
            raise ValueError("invalid Falkon state: centres [M, D] and alpha [M, T] are expected")
        self.kernel = GaussianKernel(sigma, self.kernel.block_rows)
        self.penalty = penalty
        self.centres_, self.alpha_ = centres, alpha
        self._single_output = single
        self.iterations_ = int(state.get("iterations", 0))
