"""Which matrix products may run in bfloat16: only where the CPU multiplies bfloat16 in hardware."""

from __future__ import annotations

import torch

from r1det.detection.online.config import DTYPE_CHOICES


def cpu_has_bf16_matmul() -> bool:
    """Whether this CPU multiplies bfloat16 matrices in hardware (AVX512-BF16 or AMX)."""
    cpu = getattr(torch, "cpu", None)
    checks = ("_is_avx512_bf16_supported", "_is_amx_tile_supported")  # private but stable since torch 2.1
    return any(bool(getattr(cpu, name, lambda: False)()) for name in checks)


def resolve_dtype(choice: str) -> torch.dtype:
    """``"auto"`` -> bfloat16 where :func:`cpu_has_bf16_matmul`, float32 otherwise; the others as named."""
    if choice not in DTYPE_CHOICES:
        raise ValueError(f"dtype must be one of {DTYPE_CHOICES}, got {choice!r}")
    if choice == "auto":
        return torch.bfloat16 if cpu_has_bf16_matmul() else torch.float32
    return getattr(torch, choice)
