"""Which dtype the large matrix products run in: bfloat16 where the CPU has AMX tiles, int8 (fbgemm)
elsewhere, float32 when asked.

"int8" means dynamic quantisation as PyTorch's ``quantize_dynamic`` does it: the weight (fc6/fc7, or the
stacked FALKON centres) quantised once, per output row; the input quantised per call from its range; int32
accumulation and a float32 result. fbgemm's kernels run it 2-5x faster than float32 on an AVX2 CPU, and
faster than bfloat16 on an AVX512-BF16 CPU without AMX (the kernel product 5.2 against 9.4 ms; measured in
docs/online_detection.md, `r1det bench precision`).

``torch.ao.quantization`` is marked deprecated in favour of torchao, but torchao's CPU path multiplies int8
with ``torch._int_mm``, which on this CPU is 60x slower than a float32 product (1.3 s against 36 ms for
[100, 1024] x [1024, 10500], measured), while fbgemm's packed kernels take 8.5 ms. So the eager API is used,
with its deprecation warnings silenced here and only here.
"""

from __future__ import annotations

import copy
import warnings

import torch
from torch import nn

from r1det.detection.online.config import DTYPE_CHOICES


def _cpu_reports(check: str) -> bool:
    """``torch.cpu.<check>()``, False where this torch lacks it (private but stable since torch 2.1)."""
    return bool(getattr(getattr(torch, "cpu", None), check, lambda: False)())


def cpu_has_bf16_matmul() -> bool:
    """Whether this CPU multiplies bfloat16 matrices in hardware (AVX512-BF16 or AMX)."""
    return _cpu_reports("_is_avx512_bf16_supported") or cpu_has_amx()


def cpu_has_amx() -> bool:
    """Whether this CPU has AMX tiles, where oneDNN's bfloat16 products beat fbgemm's int8 ones."""
    return _cpu_reports("_is_amx_tile_supported")


def int8_available() -> bool:
    """Whether torch has fbgemm's or x86's dynamic int8 linear kernels on this build."""
    return bool({"fbgemm", "x86"} & set(torch.backends.quantized.supported_engines))


def resolve_dtype(choice: str) -> torch.dtype:
    """``"auto"`` -> bfloat16 where :func:`cpu_has_amx`, else int8 (``torch.qint8``) where
    :func:`int8_available`, else bfloat16 where :func:`cpu_has_bf16_matmul`, else float32; the others as named
    ("int8" -> ``torch.qint8``)."""
    if choice not in DTYPE_CHOICES:
        raise ValueError(f"dtype must be one of {DTYPE_CHOICES}, got {choice!r}")
    if choice == "auto":
        if cpu_has_amx():
            return torch.bfloat16
        if int8_available():
            return torch.qint8
        return torch.bfloat16 if cpu_has_bf16_matmul() else torch.float32
    if choice == "int8":
        if not int8_available():
            raise ValueError("int8 products need torch's fbgemm or x86 quantized engine, absent from this build")
        return torch.qint8
    return getattr(torch, choice)


def int8_copy(module: nn.Module) -> nn.Module:
    """A copy of ``module`` whose ``nn.Linear`` layers run dynamic int8 products (weights per output row).

    The copy takes and returns float32 tensors; ``module`` is left as it is. A bare ``nn.Linear`` is wrapped
    in an ``nn.Sequential`` (``quantize_dynamic`` swaps children, never the module it is given).
    """
    root = copy.deepcopy(module).float().eval()
    if isinstance(root, nn.Linear):
        root = nn.Sequential(root)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*deprecated.*")
        quantized = torch.ao.quantization.quantize_dynamic(
            root, {nn.Linear: torch.ao.quantization.per_channel_dynamic_qconfig}, dtype=torch.qint8)
    if any(type(m) is nn.Linear for m in quantized.modules()):
        raise RuntimeError("quantize_dynamic left a float nn.Linear in place")
    return quantized


def int8_matmul_by(weight: torch.Tensor) -> nn.Module:
    """A module computing ``X @ weight.T`` (X Tensor[R, D] float32 -> Tensor[R, N] float32) with ``weight``
    Tensor[N, D] quantised once to int8 per row."""
    linear = nn.Linear(weight.shape[1], weight.shape[0], bias=False)
    with torch.no_grad():
        linear.weight.copy_(weight)
    return int8_copy(linear).requires_grad_(False)


def head_input_dtype(head: nn.Module) -> torch.dtype:
    """The dtype a copy of an fc head takes: that of its parameters (bfloat16 copy), float32 for an int8 copy
    (which has none: its packed weights are not parameters)."""
    first = next(head.parameters(), None)
    return first.dtype if first is not None else torch.float32
