"""Explicit spatial guidance: pull controlled joints toward their targets inside every DDIM step.

OmniControl (reference §3.3) takes gradient steps on the predicted motion. In the InterGen layout
the joint positions are feature dims 0..65, so the gradient of the control loss is known in
closed form. Moving one joint alone would tear the body apart, so the update is taken in the
space of per-frame ground-plane translations of the whole body: every joint's x/z (and the
velocities that follow from them) move together, which is what steering a character means.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .. import layout


@dataclass
class ControlSignal:
    """Targets [T, 2] (x, z in the model frame) for one joint, with a mask [T] of controlled frames."""

    targets: torch.Tensor
    mask: torch.Tensor
    joint: int = 0

    @property
    def active(self) -> bool:
        return bool(self.mask.any())


def translation_step(x0: torch.Tensor, signal: ControlSignal, mean, std, rate: float) -> torch.Tensor:
    """One gradient step of 0.5·Σ‖p_joint − target‖² with respect to per-frame body translations,
    mapped back into normalised feature space. x0: [T, 262] normalised."""
    pos = x0[:, layout.POSITIONS] * std[layout.POSITIONS] + mean[layout.POSITIONS]
    joint = pos.view(-1, 22, 3)[:, signal.joint][:, [0, 2]]
    grad = torch.where(signal.mask[:, None], joint - signal.targets, torch.zeros_like(joint))  # [T, 2]
    delta = -rate * grad
    shift = torch.zeros(x0.shape[0], 22, 3, dtype=x0.dtype)
    shift[:, :, 0] = delta[:, None, 0]
    shift[:, :, 2] = delta[:, None, 1]
    vel_shift = torch.zeros_like(shift)
    vel_shift[:-1] = shift[1:] - shift[:-1]
    out = x0.clone()
    out[:, layout.POSITIONS] += shift.view(x0.shape[0], -1) / std[layout.POSITIONS]
    out[:, layout.VELOCITIES] += vel_shift.view(x0.shape[0], -1) / std[layout.VELOCITIES]
    return out


def explicit_guidance(
    signal: ControlSignal, mean, std, steps: int, strength: float = 1.0, iterations: int = 10, final: int = 50
):
    """An ``x0_hook`` for ``ddim_sample``: ``iterations`` steps per DDIM step, ``final`` in the
    last two, so the end result meets the targets closely while early steps only nudge."""
    mean = torch.as_tensor(mean, dtype=torch.float32)
    std = torch.as_tensor(std, dtype=torch.float32)
    rate = min(1.0, 0.25 * strength)

    def hook(x0: torch.Tensor, step: int, t: int) -> torch.Tensor:
        if not signal.active or strength <= 0:
            return x0
        n = final if step >= steps - 2 else iterations
        out = x0[0]
        for _ in range(n):
            out = translation_step(out, signal, mean, std, rate)
        return torch.cat([out[None], x0[1:]]) if x0.shape[0] > 1 else out[None]

    return hook
