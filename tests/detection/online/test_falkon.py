"""FALKON against naive closed-form kernel ridge regression."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from r1det.detection.online.config import FalkonOptions
from r1det.detection.online.falkon import Falkon, FalkonPreconditioner, GaussianKernel, conjugate_gradient

TIGHT = FalkonOptions(cg_tolerance=1e-13)


def naive_kernel(X: torch.Tensor, Y: torch.Tensor, sigma: float) -> torch.Tensor:
    diff = X[:, None, :] - Y[None, :, :]
    return torch.exp(-(diff**2).sum(-1) / (2 * sigma**2))


def problem(n: int = 120, d: int = 5, t: int = 1, dtype=torch.float64, seed: int = 0):
    gen = torch.Generator().manual_seed(seed)
    X = torch.randn(n, d, generator=gen, dtype=dtype)
    W = torch.randn(d, t, generator=gen, dtype=dtype)
    Y = torch.sin(X @ W) + 0.1 * torch.randn(n, t, generator=gen, dtype=dtype)
    Xt = torch.randn(40, d, generator=gen, dtype=dtype)
    return X, Y, Xt


def test_kernel_matches_naive_and_block_products():
    X, _, Xt = problem(n=50)
    k = GaussianKernel(sigma=1.7, block_rows=7)
    K = k(X, Xt)
    torch.testing.assert_close(K, naive_kernel(X, Xt, 1.7), rtol=1e-12, atol=1e-12)
    v = torch.randn(Xt.shape[0], 3, dtype=X.dtype)
    w = torch.randn(X.shape[0], 3, dtype=X.dtype)
    torch.testing.assert_close(k.mmv(X, Xt, v), K @ v)
    torch.testing.assert_close(k.dmmv(X, Xt, v, w), K.T @ (K @ v + w))
    torch.testing.assert_close(k.dmmv(X, Xt, v), K.T @ (K @ v))


def test_kernel_empty_rows():
    k = GaussianKernel(sigma=1.0)
    X = torch.zeros(0, 4, dtype=torch.float64)
    C = torch.randn(3, 4, dtype=torch.float64)
    assert k(X, C).shape == (0, 3)
    assert k.mmv(X, C, torch.ones(3, 2, dtype=torch.float64)).shape == (0, 2)


def test_all_points_as_centres_equals_exact_krr():
    sigma, lam = 1.5, 1e-3
    X, Y, Xt = problem(n=120)
    n = X.shape[0]
    model = Falkon(GaussianKernel(sigma), lam, centres=X, maxiter=500, options=TIGHT).fit(X, Y[:, 0])
    K = naive_kernel(X, X, sigma)
    alpha = torch.linalg.solve(K + lam * n * torch.eye(n, dtype=X.dtype), Y[:, 0])
    expected = naive_kernel(Xt, X, sigma) @ alpha
    pred = model.predict(Xt)
    assert pred.shape == (Xt.shape[0],)
    rel = (pred - expected).norm() / expected.norm()
    assert rel < 1e-4


@pytest.mark.parametrize("cache_bytes", [0, 1 << 30])
def test_subsampled_centres_match_closed_form_nystrom(cache_bytes):
    sigma, lam = 2.0, 1e-3
    X, Y, Xt = problem(n=300, t=3)
    n = X.shape[0]
    opts = dataclasses.replace(TIGHT, kernel_cache_bytes=cache_bytes, block_rows=64)
    model = Falkon(GaussianKernel(sigma), lam, centres=40, maxiter=500, options=opts, seed=3).fit(X, Y)
    C = model.centres_
    assert C.shape == (40, 5)
    knm = naive_kernel(X, C, sigma)
    kmm = naive_kernel(C, C, sigma)
    alpha = torch.linalg.lstsq(knm.T @ knm + lam * n * kmm, knm.T @ Y).solution
    expected = naive_kernel(Xt, C, sigma) @ alpha
    pred = model.predict(Xt)
    assert pred.shape == (Xt.shape[0], 3)
    assert ((pred - expected).norm() / expected.norm()) < 1e-4


def test_float32_survives_and_is_close_to_float64():
    X, Y, Xt = problem(n=200)
    # Same jitter in both precisions, so only round-off differs (the jitter regularises too).
    opts = FalkonOptions(pc_epsilon_32=1e-5, pc_epsilon_64=1e-5)
    m64 = Falkon(GaussianKernel(2.0), 1e-3, centres=50, maxiter=200, options=opts).fit(X, Y[:, 0])
    m32 = Falkon(GaussianKernel(2.0), 1e-3, centres=50, maxiter=200, options=opts).fit(X.float(), Y[:, 0].float())
    p32 = m32.predict(Xt.float())
    assert p32.dtype == torch.float32 and m32.alpha_.dtype == torch.float32
    p64 = m64.predict(Xt)
    assert ((p32.double() - p64).norm() / p64.norm()) < 1e-3


def test_classifier_separates_two_clusters():
    gen = torch.Generator().manual_seed(1)
    pos = torch.randn(100, 8, generator=gen) + 3.0
    neg = torch.randn(300, 8, generator=gen) - 3.0
    X = torch.cat([pos, neg])
    Y = torch.cat([torch.ones(100), -torch.ones(300)])
    model = Falkon(GaussianKernel(3.0), 1e-3, centres=60, maxiter=100).fit(X, Y)
    s = model.predict(torch.cat([torch.randn(20, 8, generator=gen) + 3.0, torch.randn(20, 8, generator=gen) - 3.0]))
    assert (s[:20] > 0.5).all() and (s[20:] < -0.5).all()


def test_state_dict_roundtrip(tmp_path):
    X, Y, Xt = problem(n=80)
    model = Falkon(GaussianKernel(1.0), 1e-2, centres=20).fit(X.float(), Y[:, 0].float())
    path = tmp_path / "f.pt"
    torch.save(model.state_dict(), path)
    other = Falkon(GaussianKernel(99.0), 1.0)
    other.load_state_dict(torch.load(path, weights_only=True))
    assert other.kernel.sigma == 1.0
    torch.testing.assert_close(other.predict(Xt.float()), model.predict(Xt.float()))
    with pytest.raises(ValueError, match="invalid Falkon state"):
        other.load_state_dict({"sigma": 1.0})


def test_errors():
    k = GaussianKernel(1.0)
    with pytest.raises(ValueError, match="sigma"):
        GaussianKernel(0.0)
    with pytest.raises(ValueError, match="penalty"):
        Falkon(k, 0.0)
    with pytest.raises(RuntimeError, match="before fit"):
        Falkon(k, 1e-3).predict(torch.zeros(2, 3))
    with pytest.raises(ValueError, match="2d tensor"):
        Falkon(k, 1e-3).fit(torch.zeros(5), torch.zeros(5))
    with pytest.raises(ValueError, match="Y is expected"):
        Falkon(k, 1e-3).fit(torch.zeros(5, 2), torch.zeros(4))
    with pytest.raises(ValueError, match="at least one row"):
        Falkon(k, 1e-3).fit(torch.zeros(0, 2), torch.zeros(0))
    model = Falkon(k, 1e-3, centres=3).fit(torch.randn(10, 2), torch.randn(10))
    with pytest.raises(ValueError, match="columns"):
        model.predict(torch.zeros(2, 5))


def test_preconditioner_apply_inverts_factors():
    C = torch.randn(30, 4, dtype=torch.float64)
    k = GaussianKernel(1.0)
    pc = FalkonPreconditioner(1e-2, k, TIGHT)
    pc.init(C)
    v = torch.randn(30, 2, dtype=torch.float64)
    T, A = pc._LT.T, pc._LA.T
    torch.testing.assert_close(A @ (T @ pc.apply(v)), v)
    torch.testing.assert_close(T.T @ (A.T @ pc.apply_t(v)), v)
    torch.testing.assert_close(A.T @ A, T @ T.T / 30 + 1e-2 * torch.eye(30, dtype=torch.float64))
    torch.testing.assert_close(T.T @ T, k(C, C) + TIGHT.pc_epsilon_64 * 30 * torch.eye(30, dtype=torch.float64))


def test_conjugate_gradient_solves_spd_system():
    gen = torch.Generator().manual_seed(0)
    Q = torch.randn(20, 20, generator=gen, dtype=torch.float64)
    A = Q @ Q.T + 20 * torch.eye(20, dtype=torch.float64)
    b = torch.randn(20, 3, generator=gen, dtype=torch.float64)
    res = conjugate_gradient(lambda x: A @ x, b, max_iter=100, tolerance=1e-12)
    torch.testing.assert_close(res.x, torch.linalg.solve(A, b))
    assert res.iterations <= 40
    assert (res.relative_residual <= 1e-12).all()
    capped = conjugate_gradient(lambda x: A @ x, b, max_iter=2)
    assert capped.iterations == 2


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_device_follows_inputs():
    X, Y, Xt = problem(n=200)
    cpu = Falkon(GaussianKernel(2.0), 1e-3, centres=X[:50], maxiter=300, options=TIGHT).fit(X, Y[:, 0])
    gpu = Falkon(GaussianKernel(2.0), 1e-3, centres=X[:50].cuda(), maxiter=300,
                 options=TIGHT).fit(X.cuda(), Y[:, 0].cuda())
    pred = gpu.predict(Xt.cuda())
    assert pred.device.type == "cuda" and gpu.alpha_.device.type == "cuda"
    torch.testing.assert_close(pred.cpu(), cpu.predict(Xt), rtol=1e-6, atol=1e-8)


def test_fitted_values_equal_predictions_on_training_points():
    X, Y, _ = problem(n=100)
    model = Falkon(GaussianKernel(1.5), 1e-3, centres=30).fit(X, Y[:, 0])
    torch.testing.assert_close(model.fitted_values_, model.predict(X))
    streamed = Falkon(GaussianKernel(1.5), 1e-3, centres=30,
                      options=FalkonOptions(kernel_cache_bytes=0)).fit(X, Y[:, 0])
    assert streamed.fitted_values_ is None
