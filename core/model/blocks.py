"""Transformer pieces of the denoiser (reference §2.3): AdaLN, self-attention, FFN and the block.

Every sub-block is conditioned on one vector per sample, e = timestep embedding + text embedding,
through its own AdaLN. Module names follow the official code (``sa_block.norm.emb_layers.1`` …) so
state-dict keys read the same as the reference's §6.
"""

from __future__ import annotations

import torch
from torch import nn


def zero_module(module: nn.Module) -> nn.Module:
    for p in module.parameters():
        nn.init.zeros_(p)
    return module


class AdaLN(nn.Module):
    """LN(h)·(1+scale) + shift with (scale, shift) predicted from e; the identity LN at init."""

    def __init__(self, dim: int):
        super().__init__()
        self.ln = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        self.emb_layers = nn.Sequential(nn.SiLU(), zero_module(nn.Linear(dim, 2 * dim)))

    def forward(self, h: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
        # h [B, N, D], e [B, D]
        scale, shift = self.emb_layers(e)[:, None].chunk(2, dim=-1)
        return self.ln(h) * (1 + scale) + shift


class SelfAttention(nn.Module):
    """MHA(AdaLN(h)); a zero key/value is appended so a row with every key masked stays finite."""

    def __init__(self, dim: int, heads: int, dropout: float):
        super().__init__()
        self.norm = AdaLN(dim)
        self.attention = nn.MultiheadAttention(
            dim, heads, dropout=dropout, batch_first=True, add_zero_attn=True
        )

    def forward(self, h: torch.Tensor, e: torch.Tensor, key_padding_mask: torch.Tensor) -> torch.Tensor:
        # key_padding_mask [B, N]: True where the token must not be attended to
        y = self.norm(h, e)
        return self.attention(y, y, y, key_padding_mask=key_padding_mask, need_weights=False)[0]


class FeedForward(nn.Module):
    def __init__(self, dim: int, ff_size: int, dropout: float):
        super().__init__()
        self.norm = AdaLN(dim)
        self.linear1 = nn.Linear(dim, ff_size)
        self.activation = nn.GELU()
        self.dropout = nn.Dropout(dropout)
        self.linear2 = zero_module(nn.Linear(ff_size, dim))

    def forward(self, h: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
        return self.linear2(self.dropout(self.activation(self.linear1(self.norm(h, e)))))


class Block(nn.Module):
    """SA over the T target tokens, then SA over target + condition tokens, then FFN.

    h holds (P+1)·T tokens, person-major (target first). With P = 0 it is SA → SA → FFN.
    """

    def __init__(self, dim: int, heads: int, ff_size: int, dropout: float):
        super().__init__()
        self.sa_block = SelfAttention(dim, heads, dropout)
        self.condition_sa_block = SelfAttention(dim, heads, dropout)
        self.ffn = FeedForward(dim, ff_size, dropout)

    def forward(
        self, h: torch.Tensor, T: int, e: torch.Tensor, target_pad: torch.Tensor, all_pad: torch.Tensor
    ) -> torch.Tensor:
        target = h[:, :T]
        target = target + self.sa_block(target, e, target_pad)
        h = torch.cat([target, h[:, T:]], dim=1) if h.shape[1] > T else target
        h = h + self.condition_sa_block(h, e, all_pad)
        return h + self.ffn(h, e)
