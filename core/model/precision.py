"""Which float type the denoiser runs in: bfloat16 where the hardware multiplies it natively.

On a CPU with AMX or AVX512-BF16 a bfloat16 denoiser runs about twice as fast as float32 (the
matmuls several times faster); elsewhere bfloat16 is emulated and slower, so "auto" keeps float32.
The sampler's own arithmetic (DDIM update, guidance mix, spatial guidance) stays float32 either way.
The choice depends only on the machine, never on a timing, so a seed gives the same motion on it.
"""

from __future__ import annotations

import torch

PRECISIONS = ("auto", "float32", "bfloat16")
_DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16}


def native_bfloat16(device: str | torch.device = "cpu") -> bool:
    """Whether ``device`` computes bfloat16 matmuls in hardware."""
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    if device.type != "cpu":
        return False
    # torch exposes these CPU feature checks only privately; a build without them keeps float32.
    checks = ("_is_amx_tile_supported", "_is_avx512_bf16_supported")
    return any(getattr(torch.cpu, name, lambda: False)() for name in checks)


def resolve(precision: str, device: str | torch.device = "cpu") -> torch.dtype:
    """The dtype of a precision name; "auto" is bfloat16 exactly where it is native."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, not {precision!r}")
    if precision == "auto":
        return torch.bfloat16 if native_bfloat16(device) else torch.float32
    return _DTYPES[precision]
