"""The x0-predicting transformer shared by the generation and the interaction module (reference §2.3).

Tokens are person-major: the N tokens of the noisy target first, then the N tokens of each clean
condition person. Every person's tokens get positions 0..N-1 (no identity embedding); the
condition people share the target's motion embedding. A token holds ``config.frames_per_token``
consecutive frames (N = ⌈T / frames_per_token⌉; the last token is padded with zero frames, which
are masked out of the attention only when the whole token is padding). Everything outside this
module sees frames: inputs, outputs and the spatial hint are per frame, and only the per-block
features and injections exchanged between the modules are per token.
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
        D, self.frames_per_token = config.latent_dim, config.frames_per_token
        self.register_buffer("pe", sinusoidal_table(config.max_len, D), persistent=False)
        self.time_embed = nn.Sequential(nn.Linear(D, D), nn.SiLU(), nn.Linear(D, D))
        self.text_embed = nn.Linear(config.text_dim, D)
        self.motion_embed = nn.Linear(config.input_dim * config.frames_per_token, D)
        self.blocks = nn.ModuleList(
            Block(D, config.num_heads, config.ff_size, config.dropout) for _ in range(config.num_layers)
        )
        self.out = zero_module(nn.Linear(D, config.input_dim * config.frames_per_token)) if output else None

    def tokens(self, frames: torch.Tensor) -> torch.Tensor:
        """[..., T, C] per frame -> [..., N, frames_per_token·C] per token (zero frames pad the last)."""
        k = self.frames_per_token
        if k == 1:
            return frames
        T = frames.shape[-2]
        pad = -T % k
        if pad:
            frames = torch.cat([frames, frames.new_zeros(*frames.shape[:-2], pad, frames.shape[-1])], -2)
        return frames.reshape(*frames.shape[:-2], (T + pad) // k, k * frames.shape[-1])

    def token_mask(self, mask: torch.Tensor) -> torch.Tensor:
        """[..., T] valid frames -> [..., N] tokens that hold at least one valid frame."""
        return self.tokens(mask.bool()[..., None]).any(-1)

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
        injections: one [B,N,D] per block added to the target tokens after that block,
        hint_features [B,T,D] per frame, added to the target's token features before the first block
        (the spatial control branch's encoded hint).

        Returns x0 [B,T,262], or with ``return_features`` the per-block target token features [[B,N,D]].
        """
        B, T, _ = x.shape
        k = self.frames_per_token
        N = -(-T // k)
        if self.pe.shape[0] < N:
            raise ValueError(f"{T} frames exceed the positional table ({self.pe.shape[0]} tokens)")
        if k > 1:  # padding frames share a token with valid ones: their values must not count
            x = x * mask[..., None].to(x.dtype)
        e = self.time_embed(self.pe[t]) + self.text_embed(text)  # [B, D]
        h = self.motion_embed(self.tokens(x)) + self.pe[:N]  # [B, N, D]
        if hint_features is not None:  # per frame; a token gets the sum of its frames'
            h = h + (hint_features if k == 1 else self.tokens(hint_features).unflatten(-1, (k, -1)).sum(-2))
        target_pad = ~self.token_mask(mask)
        all_pad = target_pad
        if conditions is not None and conditions.shape[1] > 0:
            P = conditions.shape[1]
            valid = torch.ones(B, P, T, dtype=torch.bool, device=x.device) if cond_mask is None else cond_mask
            if k > 1:
                conditions = conditions * valid[..., None].to(conditions.dtype)
            c = self.motion_embed(self.tokens(conditions)) + self.pe[:N]  # [B, P, N, D]
            h = torch.cat([h, c.reshape(B, P * N, -1)], dim=1)
            all_pad = torch.cat([target_pad, ~self.token_mask(valid).reshape(B, P * N)], dim=1)

        features = []
        last = len(self.blocks) - 1
        for i, block in enumerate(self.blocks):
            # Only the target's features leave the module, so its last block skips the conditions'.
            h = block(h, N, e, target_pad, all_pad, target_only=return_features and i == last)
            if return_features:
                features.append(h[:, :N])
            if injections is not None:
                h = torch.cat([h[:, :N] + injections[i], h[:, N:]], dim=1)
        if return_features:
            return features
        out = self.out(h[:, :N])  # [B, N, k·262]
        return out if k == 1 else out.reshape(B, N * k, -1)[:, :T]
