"""Whether a device computes bfloat16 natively, which decides what ``mixed_precision`` does on it.

bfloat16 autocast pays only where the hardware has bfloat16 matmuls. CPUs without them (no AVX512-BF16, AMX or
AVX-NE-CONVERT, and oneDNN's bfloat16 path also needs AVX512BW/VL/DQ) emulate it: on an AMD EPYC with AVX2 only, a
(1920 x 512) @ (512 x 2048) matmul on one thread took 433 ms in bfloat16 against 46 ms in float32, 9.4x slower
(``python benchmarks/mixed_precision.py --matmul-only``, ``benchmarks/results/mixed_precision_matmul_avx2.md``), and
oneDNN's packed bfloat16 linears are refused outright. There ``mixed_precision=True`` runs in float32 instead (with a
warning): the setting means "bfloat16 where it is faster", as the package's ``cpu`` profiles use it.
"""

from __future__ import annotations

import warnings

import torch


def native_bfloat16(device: torch.device | str) -> bool:
    """Whether ``device`` computes bfloat16 matmuls in hardware (CUDA: compute capability 8.0 or later; CPU: oneDNN's
    bfloat16 path, ``torch.ops.mkldnn._is_mkldnn_bf16_supported``; other devices: assumed)."""
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported(including_emulation=False)
    if device.type == "cpu":
        check = getattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", None)
        return bool(check()) if check is not None else False
    return True


def bfloat16_enabled(mixed_precision: bool, device: torch.device | str) -> bool:
    """Whether ``mixed_precision`` runs in bfloat16 on ``device``: only where the device has native bfloat16."""
    return bool(mixed_precision) and native_bfloat16(device)


def warn_if_emulated(mixed_precision: bool, device: torch.device | str) -> None:
    """Warn that ``mixed_precision=True`` runs in float32 on a device without native bfloat16."""
    if mixed_precision and not native_bfloat16(device):
        warnings.warn(
            f"mixed_precision=True, but {torch.device(device)} has no native bfloat16 (oneDNN's bfloat16 path needs "
            "AVX512-BF16, AMX or AVX-NE-CONVERT, or AVX512BW/VL/DQ; CUDA needs compute capability 8.0), where bfloat16 "
            "is emulated and ~9x slower than float32: this model trains and plans in float32 here",
            stacklevel=3,
        )
