"""Cosine noise schedule, forward noising and the training objective (reference §2.6, §2.8, §2.9).

The network predicts x0; only the target person is noised, condition people stay clean.
Text and condition-person dropout happen here and nowhere else, so sampling never drops
anything (the official code also dropped condition people at inference, reference §7.3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from .implicit import drop_hints, hint_error, hint_from_motion, hint_loss
from .losses import PLANTED_T_MAX, interaction_losses, planted_foot_loss, target_losses


@dataclass(frozen=True)
class Schedule:
    betas: torch.Tensor  # [N] float64
    alphas_cumprod: torch.Tensor  # [N] float64, ᾱ_t = Π_{i<=t} (1 - β_i)

    @property
    def num_steps(self) -> int:
        return self.betas.shape[0]


def cosine_schedule(num_steps: int = 1000, max_beta: float = 0.999, s: float = 0.008) -> Schedule:
    """β_i = min(1 − f(i+1)/f(i), max_beta), f(u) = cos²((u/N + s)/(1 + s)·π/2)."""

    def f(u):
        return math.cos((u / num_steps + s) / (1 + s) * math.pi / 2) ** 2

    betas = torch.tensor([min(1 - f(i + 1) / f(i), max_beta) for i in range(num_steps)], dtype=torch.float64)
    return Schedule(betas, torch.cumprod(1 - betas, dim=0))


def q_sample(schedule: Schedule, x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
    """x_t = √ᾱ_t·x0 + √(1−ᾱ_t)·ε for x0 [B, ...], t [B]."""
    a = schedule.alphas_cumprod.to(x0.device)[t].to(x0.dtype).reshape(-1, *([1] * (x0.dim() - 1)))
    return a.sqrt() * x0 + (1 - a).sqrt() * noise


def drop_text(text: torch.Tensor, p: float, generator=None) -> torch.Tensor:
    """Classifier-free-guidance dropout: each sample's text vector becomes 0 with probability p."""
    keep = torch.rand(text.shape[0], generator=generator, device=text.device) >= p
    return text * keep[:, None].to(text.dtype)


def drop_people(cond_mask: torch.Tensor, p: float, generator=None) -> torch.Tensor:
    """Hide each condition person of each sample (all its frames) with probability p. [B,P,T] bool."""
    B, P, _ = cond_mask.shape
    keep = torch.rand(B, P, 1, generator=generator, device=cond_mask.device) >= p
    return cond_mask & keep


def training_loss(model, schedule: Schedule, batch: dict, stage: int, normalizer, generator=None):
    """One diffusion training objective. Returns (total, {term: detached unweighted value}).

    batch: "motion" [B,T,262] normalised, "mask" [B,T] bool, "text" [B,text_dim]; stage 2 also
    "cond" [B,P,T,262] normalised and "cond_mask" [B,P,T] bool, and optionally "individual"
    [B,text_dim], the text the generation module reads instead of "text"; stage 3 "hint_mask" [B,T,66] bool,
    the controlled coordinates, whose hint is the clip's own positions. ``normalizer`` has
    ``mean``/``std`` ([262], numpy or torch). Stages 1 and 3 ignore any "cond" in the batch.

    Stage 3 (the control branch) uses the stage-1 losses: the hint is the ground truth, so meeting
    it is part of denoising. Its "hint_m" term (metres off the hint, all timesteps) is reported,
    not optimised. ``config.hint_drop`` of the samples lose their whole hint but still run through
    the branch, which so learns to leave a motion alone when nothing is controlled.
    """
    if stage not in (1, 2, 3):
        raise ValueError(f"stage must be 1, 2 or 3, not {stage}")
    config = model.config
    if stage == 3 and not config.control_branch:
        raise ValueError("stage 3 trains the control branch, which this model does not have")
    x0, mask, text = batch["motion"], batch["mask"].bool(), batch["text"].to(batch["motion"].dtype)
    B = x0.shape[0]
    t = torch.randint(0, schedule.num_steps, (B,), generator=generator, device=x0.device)
    noise = torch.randn(x0.shape, generator=generator, device=x0.device, dtype=x0.dtype)
    x_t = q_sample(schedule, x0, t, noise)
    individual = batch.get("individual")
    if individual is not None:  # dropped with the text it is part of
        keep = drop_text(torch.ones(B, 1, device=x0.device, dtype=x0.dtype), config.text_drop, generator)
        text, individual = text * keep, individual.to(x0.dtype) * keep
    else:
        text = drop_text(text, config.text_drop, generator)
    cond = cond_mask = None
    if stage == 2:
        cond, cond_mask = batch["cond"], batch["cond_mask"].bool()
        people = drop_people(cond_mask, config.cond_drop, generator)
        pred = model(x_t, t, text, mask, cond, people, individual=individual)
    elif stage == 3:
        hint_mask = drop_hints(batch["hint_mask"].bool() & mask[..., None], config.hint_drop, generator)
        hint = hint_from_motion(x0, hint_mask)
        pred = model(x_t, t, text, mask, hint=hint, hint_mask=hint_mask, gate_hints=False)
    else:
        pred = model(x_t, t, text, mask)

    # Under bfloat16 autocast the network's output is bfloat16; the losses (positions, cross
    # products, distance maps) run in float32 whatever the autocast.
    pred = pred.float()
    with torch.autocast(x0.device.type, enabled=False):
        weight = t <= config.t_bar
        terms = target_losses(pred, x0, mask, weight, normalizer)
        terms["contact"] = planted_foot_loss(pred, x0, mask, t <= PLANTED_T_MAX, normalizer)
        if stage == 2:
            terms.update(interaction_losses(pred, x0, cond, mask, cond_mask, weight, normalizer))
        if stage == 3:
            terms["hint"] = hint_loss(pred, hint, hint_mask)
        total = sum(config.loss_weights[k] * v for k, v in terms.items())
        if stage == 3:
            terms["hint_m"] = hint_error(pred, hint, hint_mask, normalizer.std)
    return total, {k: v.detach() for k, v in terms.items()}
