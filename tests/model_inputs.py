"""Random models and inputs shared by the network tests: every path of a model shows in its output."""

from __future__ import annotations

import torch

from core.model import ModelConfig

B, T = 2, 12


def randomized(module: torch.nn.Module, seed: int = 0, scale: float = 0.2) -> torch.nn.Module:
    """Every parameter random (zero-inits included), so every path shows in the output."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * scale)
    return module.eval()


def inputs(config: ModelConfig, P: int, seed: int = 1):
    """(x, t, text, mask, cond, cond_mask) for B samples of T frames with P condition people; the
    second sample is shorter (padding from frame 9)."""
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(B, T, config.input_dim, generator=g)
    t = torch.tensor([3, 650])
    text = torch.randn(B, config.text_dim, generator=g)
    mask = torch.ones(B, T, dtype=torch.bool)
    mask[1, 9:] = False
    cond = torch.randn(B, P, T, config.input_dim, generator=g)
    return x, t, text, mask, cond, mask[:, None].repeat(1, P, 1)
