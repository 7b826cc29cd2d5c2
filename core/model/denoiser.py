"""The x0-predicting transformer shared by the generation and the interaction module (reference §2.3).

Tokens are person-major: the T frames of the noisy target first, then the T frames of each clean
condition person. Every person's frames get positions 0..T-1 (no identity embedding); the
condition people share the target's motion embedding.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from .blocks import Block, zero_module
from .config import ModelConfig


def sinusoidal_table(length: int, dim: int) -> torch.Tensor:
    """PE[n, 2i] = sin(n·10000^(-2i/dim)), PE[n, 2i+1] = cos(same)."""
    position = torch.arange(length, dtype=torch.float64)[:, None]
    freq = torch.exp(torch.arange(0, dim, 2, dtype=torch.float64) * (-math.log(10000.0) / dim))
    pe = torch.zeros(length, dim, dtype=torch.float64)
    pe[:, 0::2] = torch.sin(position * freq)
    pe[:, 1::2] = torch.cos(position * freq)
    return pe.float()


class Denoiser(nn.Module):
    def __init__(self, config: ModelConfig, output: bool = True):
        """``output=False`` builds the interaction module, which only returns features."""
        super().__init__()
        D = config.latent_dim
        self.register_buffer("pe", sinusoidal_table(config.max_len, D), persistent=False)
        self.time_embed = nn.Sequential(nn.Linear(D, D), nn.SiLU(), nn.Linear(D, D))
        self.text_embed = nn.Linear(config.text_dim, D)
        self.motion_embed = nn.Linear(config.input_dim, D)
        self.blocks = nn.ModuleList(
            Block(D, config.num_heads, config.ff_size, config.dropout) for _ in range(config.num_layers)
        )
        self.out = zero_module(nn.Linear(D, config.input_dim)) if output else None

    def forward(
        self,
        x: torch.Tensor,
        t: torch.Tensor,
        text: torch.Tensor,
        mask: torch.Tensor,
        conditions: torch.Tensor | None = None,
        cond_mask: torch.Tensor | None = None,
        injections: list[torch.Tensor] | None = None,
        return_features: bool = False,
        hint_features: torch.Tensor | None = None,
    ):
        """x [B,T,262] noisy target, t [B] diffusion index, text [B,text_dim], mask [B,T] (True = valid
        frame), conditions [B,P,T,262] clean people (P >= 0) with cond_mask [B,P,T] (None = all valid),
        injections: one [B,T,D] per block added to the target tokens after that block,
        hint_features [B,T,D] added to the target's token features before the first block (the
        spatial control branch's encoded hint).

        Returns x0 [B,T,262], or with ``return_features`` the per-block target features [[B,T,D]].
        """
        B, T, _ = x.shape
        if self.pe.shape[0] < T:
            raise ValueError(f"{T} frames exceed the positional table ({self.pe.shape[0]})")
        e = self.time_embed(self.pe[t]) + self.text_embed(text)  # [B, D]
        h = self.motion_embed(x) + self.pe[:T]  # [B, T, D]
        if hint_features is not None:
            h = h + hint_features
        target_pad = ~mask.bool()
        all_pad = target_pad
        if conditions is not None and conditions.shape[1] > 0:
            P = conditions.shape[1]
            c = self.motion_embed(conditions) + self.pe[:T]  # [B, P, T, D]
            h = torch.cat([h, c.reshape(B, P * T, -1)], dim=1)
            valid = torch.ones(B, P, T, dtype=torch.bool, device=x.device) if cond_mask is None else cond_mask
            all_pad = torch.cat([target_pad, ~valid.bool().reshape(B, P * T)], dim=1)

        features = []
        last = len(self.blocks) - 1
        for i, block in enumerate(self.blocks):
            # Only the target's features leave the module, so its last block skips the conditions'.
            h = block(h, T, e, target_pad, all_pad, target_only=return_features and i == last)
            if return_features:
                features.append(h[:, :T])
            if injections is not None:
                h = torch.cat([h[:, :T] + injections[i], h[:, T:]], dim=1)
        if return_features:
            return features
        return self.out(h[:, :T])
