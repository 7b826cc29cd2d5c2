"""What this machine's matrix multiplications reach: the peak the benchmarks (``python -m
core.tools.bench``, with and without ``--train``) hold their achieved GFLOP/s against."""

from __future__ import annotations

import time

import torch


def matmul_peak(dtype: torch.dtype = torch.float32, n: int = 1024, repeats: int = 20) -> float:
    """GFLOP/s of a square matmul, the best of a few runs."""
    a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t)
    return 2 * n**3 / best / 1e9
