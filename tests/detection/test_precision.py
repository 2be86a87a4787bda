"""Which dtype the large products run in, and the int8 copies that run them on an AVX2 CPU."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from r1det.detection.precision import cpu_has_amx, head_input_dtype, int8_copy, int8_matmul_by, resolve_dtype


def test_resolve_dtype_names_and_auto():
    assert resolve_dtype("float32") == torch.float32
    assert resolve_dtype("bfloat16") == torch.bfloat16
    assert resolve_dtype("int8") == torch.qint8
    assert resolve_dtype("auto") == (torch.bfloat16 if cpu_has_amx() else torch.qint8)
    with pytest.raises(ValueError, match="float16"):
        resolve_dtype("float16")


def test_int8_copy_swaps_every_linear_and_leaves_the_original():
    gen = torch.Generator().manual_seed(0)
    head = nn.Sequential(nn.Flatten(1), nn.Linear(64, 32), nn.ReLU(), nn.Linear(32, 16))
    x = torch.rand(20, 4, 4, 4, generator=gen)
    copy = int8_copy(head)
    assert not any(type(m) is nn.Linear for m in copy.modules())
    assert sum(type(m) is nn.Linear for m in head.modules()) == 2  # the original is untouched
    assert head_input_dtype(copy) == torch.float32 and head_input_dtype(head) == torch.float32
    assert head_input_dtype(head.to(torch.bfloat16)) == torch.bfloat16
    with torch.no_grad():
        exact, low = head.float()(x), copy(x)
    assert low.dtype == torch.float32 and not torch.equal(low, exact)
    assert (low - exact).norm() < 3e-2 * exact.norm()


def test_int8_matmul_by_a_matrix():
    gen = torch.Generator().manual_seed(1)
    weight, X = torch.randn(300, 48, generator=gen), torch.randn(25, 48, generator=gen)
    by = int8_matmul_by(weight)  # a bare Linear is wrapped, or quantize_dynamic would leave it float
    with torch.no_grad():
        got = by(X)
    exact = X @ weight.T
    assert got.shape == (25, 300) and not torch.equal(got, exact)
    assert (got - exact).norm() < 3e-2 * exact.norm()
