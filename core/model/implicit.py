"""Implicit spatial control (reference §3.4, OmniControl's "realism guidance"): the hint encoder and
the hint tensors the control branch reads.

A hint says where some joints must be on some frames: global positions, normalised with the
feature statistics of dims 0..65 (the InterGen layout stores exactly those positions there), so the
hint of a training clip is its own normalised features masked. Uncontrolled entries are zero.

"Unconstrained" is per dimension, not per joint: a pelvis path fixes x and z but leaves the height
free. A zero alone cannot say that (normalised 0 is the mean, a legal height), so the encoder also
reads the per-dimension mask: its input per frame is [hint·mask (66), mask (66)]. Otherwise it is
OmniControl's HintBlock: four linears without activations, the last zero-initialised, the result
multiplied by the per-frame indicator "any dimension controlled".
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from .. import layout
from .blocks import zero_module
from .control import ControlSignal

HINT_DIM = layout.POSITIONS.stop - layout.POSITIONS.start  # 66 = 22 joints × (x, y, z)
CONTROL_JOINTS = (0, 10, 11, 15, 20, 21)  # pelvis, feet, head, wrists (OmniControl's set)


class HintBlock(nn.Module):
    def __init__(self, dim: int):
        super().__init__()
        self.layers = nn.Sequential(
            nn.Linear(2 * HINT_DIM, dim),
            nn.Linear(dim, dim),
            nn.Linear(dim, dim),
            zero_module(nn.Linear(dim, dim)),
        )
        # Scale-preserving init of the first three (PyTorch's default shrinks a linear chain by about
        # √3 a layer), so the hint reaches the tokens at the size of the motion features.
        for layer in self.layers[:-1]:
            nn.init.normal_(layer.weight, std=layer.in_features**-0.5)
            nn.init.zeros_(layer.bias)

    def forward(self, hint: torch.Tensor, hint_mask: torch.Tensor) -> torch.Tensor:
        """hint [B,T,66] normalised positions, hint_mask [B,T,66] bool -> token features [B,T,D],
        zero on frames without any controlled dimension."""
        m = hint_mask.to(hint.dtype)
        h = self.layers(torch.cat([hint * m, m], dim=-1))
        return h * hint_mask.any(-1, keepdim=True).to(h.dtype)


def hint_from_motion(x0: torch.Tensor, hint_mask: torch.Tensor) -> torch.Tensor:
    """The hint a clip gives itself: its normalised positions where controlled. x0 [...,T,262]."""
    return x0[..., layout.POSITIONS] * hint_mask.to(x0.dtype)


def drop_hints(hint_mask: torch.Tensor, p: float, generator=None) -> torch.Tensor:
    """Empty the whole hint of each sample with probability p. [B,T,66] bool."""
    keep = torch.rand(hint_mask.shape[0], generator=generator, device=hint_mask.device) >= p
    return hint_mask & keep[:, None, None]


def hint_from_signal(signal: ControlSignal, mean, std) -> tuple[torch.Tensor, torch.Tensor]:
    """(hint [T,66], mask [T,66]) of a ground-plane path: x and z of ``signal.joint`` on the frames of
    ``signal.mask``; the joint's height and every other joint stay free."""
    targets = torch.as_tensor(signal.targets, dtype=torch.float32)
    T = targets.shape[0]
    mean = torch.as_tensor(np.asarray(mean)[layout.POSITIONS], dtype=torch.float32)
    std = torch.as_tensor(np.asarray(std)[layout.POSITIONS], dtype=torch.float32)
    dims = [3 * signal.joint, 3 * signal.joint + 2]
    frames = torch.as_tensor(signal.mask, dtype=torch.bool)
    hint = torch.zeros(T, HINT_DIM)
    mask = torch.zeros(T, HINT_DIM, dtype=torch.bool)
    mask[:, dims] = frames[:, None]
    values = (targets - mean[dims]) / std[dims]
    hint[:, dims] = torch.where(frames[:, None], values, torch.zeros_like(values))
    return hint, mask


def hint_loss(pred: torch.Tensor, hint: torch.Tensor, hint_mask: torch.Tensor) -> torch.Tensor:
    """Mean squared difference in normalised units between predicted and hinted coordinates, over
    controlled entries (0 when there are none): stage 3's optional "hint" loss term."""
    m = hint_mask.to(pred.dtype)
    return ((pred[..., layout.POSITIONS] - hint) ** 2 * m).sum() / m.sum().clamp(min=1.0)


def hint_error(pred: torch.Tensor, hint: torch.Tensor, hint_mask: torch.Tensor, std) -> torch.Tensor:
    """Mean absolute distance in metres between predicted and hinted coordinates, over controlled
    entries (0 when there are none). pred [...,T,262] and hint normalised; std [262]."""
    std = torch.as_tensor(std, dtype=pred.dtype, device=pred.device)[layout.POSITIONS]
    m = hint_mask.to(pred.dtype)
    err = (pred[..., layout.POSITIONS] - hint).abs() * std * m
    return err.sum() / m.sum().clamp(min=1.0)
