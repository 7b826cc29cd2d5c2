"""Transformer pieces of the denoiser (reference §2.3): AdaLN, self-attention, FFN and the block.

Every sub-block is conditioned on one vector per sample, e = timestep embedding + text embedding,
through its own AdaLN. Module names follow the official code (``sa_block.norm.emb_layers.1`` …) so
state-dict keys read the same as the reference's §6.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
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


class MultiHeadAttention(nn.Module):
    """``nn.MultiheadAttention(dim, heads, batch_first=True, add_zero_attn=True)`` with the same
    parameters (so the same state-dict keys), computed as one packed projection of contiguous
    [B, N, D] tokens and one fused ``scaled_dot_product_attention``.

    Why not the torch module: with ``add_zero_attn`` it takes its slow path (sequence-first copies,
    a separate bias add, a mask even when every key is valid), which is most of the sampler's time
    on a CPU. Here the mask is dropped when nothing is masked, and ``queries`` computes only the
    first tokens' outputs (the interaction module's last block needs the target's alone).
    """

    def __init__(self, dim: int, heads: int, dropout: float):
        super().__init__()
        self.heads, self.dropout = heads, dropout
        self.explicit_training = True  # see _explicit_attention; the training bench turns it off
        self.in_proj_weight = nn.Parameter(torch.empty(3 * dim, dim))
        self.in_proj_bias = nn.Parameter(torch.zeros(3 * dim))
        self.out_proj = nn.Linear(dim, dim)
        nn.init.xavier_uniform_(self.in_proj_weight)  # torch's own initialisation of these weights
        nn.init.zeros_(self.out_proj.bias)

    def _project(self, x: torch.Tensor, q_len: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Queries of the first ``q_len`` tokens, keys and values of all, each [B, H, n, D / H]."""
        B, N, D = x.shape
        H = self.heads
        w, b = self.in_proj_weight, self.in_proj_bias
        if q_len == N:
            q, k, v = F.linear(x, w, b).view(B, N, 3, H, D // H).permute(2, 0, 3, 1, 4)
            return q, k, v
        q = F.linear(x[:, :q_len], w[:D], b[:D]).view(B, q_len, H, D // H).transpose(1, 2)
        k, v = F.linear(x, w[D:], b[D:]).view(B, N, 2, H, D // H).permute(2, 0, 3, 1, 4)
        return q, k, v

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        """The attention's logits q·k/√d [B, H, N, N] over the tokens ``x`` [B, N, D] (the zero key's
        are 0): what grows until a long run's loss runs away (core.training_state)."""
        q, k, _ = self._project(x, x.shape[1])
        return (q @ k.transpose(-1, -2)) * q.shape[-1] ** -0.5

    def forward(
        self, x: torch.Tensor, key_padding_mask: torch.Tensor | None = None, queries: int | None = None
    ) -> torch.Tensor:
        """x [B, N, D]; key_padding_mask [B, N] True where a key must be ignored; the outputs of the
        first ``queries`` tokens (all by default) -> [B, queries, D]."""
        B, N, D = x.shape
        H = self.heads
        q_len = N if queries is None else queries
        q, k, v = self._project(x, q_len)
        zero = k.new_zeros(B, H, 1, D // H)  # the appended zero key and value (add_zero_attn)
        k, v = torch.cat([k, zero], dim=2), torch.cat([v, zero], dim=2)
        mask = None
        if key_padding_mask is not None and bool(key_padding_mask.any()):
            keep = torch.cat([~key_padding_mask, key_padding_mask.new_ones(B, 1)], dim=1)
            mask = keep[:, None, None, :]
        if (
            self.explicit_training
            and q.dtype == torch.bfloat16
            and q.requires_grad
            and q.device.type == "cpu"
        ):
            y = _explicit_attention(q, k, v, mask)
        else:
            # Attention weights are dropped only on the training bench's emulation of the earlier
            # path: every model here was trained on the bfloat16 path, which never drops them, and
            # a run on a CPU or GPU without it must train the same model (measured on a float32 CPU:
            # continuing the default with them dropped took the contact loss from 0.0003 to 0.017).
            drop = self.dropout if self.training and not self.explicit_training else 0.0
            y = F.scaled_dot_product_attention(q, k, v, mask, drop)
        return self.out_proj(y.transpose(1, 2).reshape(B, q_len, D))


def _explicit_attention(q, k, v, keep: torch.Tensor | None) -> torch.Tensor:
    """softmax(q·kᵀ/√d)·v as two batched matmuls, for bfloat16 training on a CPU.

    Why: there torch's fused CPU kernel runs its backward pass at a fraction of the AMX matmul speed
    (2.6x slower forward + backward at the training shapes, measured by ``python -m core.tools.bench
    --train``). The attention weights are not dropped out on this path: a CPU draws about 100 M
    random numbers a second, so dropping [B, H, N, N] weights cost more than the attention itself;
    the feed-forward dropout stays."""
    scores = q @ k.transpose(-1, -2) * q.shape[-1] ** -0.5
    if keep is not None:
        scores = scores.masked_fill(~keep, float("-inf"))
    return torch.softmax(scores, dim=-1) @ v


class SelfAttention(nn.Module):
    """MHA(AdaLN(h)); a zero key/value is appended so a row with every key masked stays finite."""

    def __init__(self, dim: int, heads: int, dropout: float):
        super().__init__()
        self.norm = AdaLN(dim)
        self.attention = MultiHeadAttention(dim, heads, dropout)

    def forward(
        self, h: torch.Tensor, e: torch.Tensor, key_padding_mask: torch.Tensor, queries: int | None = None
    ) -> torch.Tensor:
        # key_padding_mask [B, N]: True where the token must not be attended to
        return self.attention(self.norm(h, e), key_padding_mask, queries)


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
        self,
        h: torch.Tensor,
        T: int,
        e: torch.Tensor,
        target_pad: torch.Tensor,
        all_pad: torch.Tensor,
        target_only: bool = False,
    ) -> torch.Tensor:
        """``target_only`` returns just the T target tokens, computing nothing the condition
        tokens would only need in a later block (the interaction module's last block)."""
        target = h[:, :T]
        target = target + self.sa_block(target, e, target_pad)
        h = torch.cat([target, h[:, T:]], dim=1) if h.shape[1] > T else target
        if target_only:
            h = target + self.condition_sa_block(h, e, all_pad, queries=T)
        else:
            h = h + self.condition_sa_block(h, e, all_pad)
        return h + self.ffn(h, e)
