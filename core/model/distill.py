"""Guidance distillation (Meng et al. 2023, "On Distillation of Guided Diffusion Models", stage 1):
a student that predicts, in one network pass, what classifier-free guidance makes of two.

The teacher's guided x̂0 (``sampler.guided_denoiser``: its scale and smoothing, the same
conditioning: people, own text) at x_t = q_sample(x0, t) from training data is the student's
target, t uniform over the whole schedule. The student starts as a copy of the teacher, so it
only has to learn what guidance adds. Sampling with it then costs one pass a step instead of two.
"""

from __future__ import annotations

import torch

from .diffusion import Schedule, q_sample
from .sampler import guided_denoiser


def guidance_distillation_loss(
    student, teacher, schedule: Schedule, batch: dict, scale: float, smoothing: float, generator=None
):
    """(loss, terms): the masked mean squared error between the student's x̂0 and the teacher's
    guided x̂0. ``batch`` as ``diffusion.training_loss`` takes it ("motion", "mask", "text",
    optionally "cond"/"cond_mask" and "individual")."""
    x0, mask = batch["motion"], batch["mask"].bool()
    B = x0.shape[0]
    t = torch.randint(0, schedule.num_steps, (B,), generator=generator, device=x0.device)
    noise = torch.randn(x0.shape, generator=generator, device=x0.device, dtype=x0.dtype)
    x_t = q_sample(schedule, x0, t, noise)
    conditioning = {"mask": mask, "cond": batch.get("cond"), "cond_mask": batch.get("cond_mask")}
    if conditioning["cond_mask"] is not None:
        conditioning["cond_mask"] = conditioning["cond_mask"].bool()
    if batch.get("individual") is not None:
        conditioning["individual"] = batch["individual"]
    with torch.no_grad():
        target = guided_denoiser(teacher, batch["text"], scale, smoothing, **conditioning)(x_t, t)
    pred = student(x_t, t, batch["text"], **conditioning).float()
    w = mask[..., None].to(pred.dtype)
    loss = ((pred - target.float()) ** 2 * w).sum() / (w.sum() * pred.shape[-1]).clamp_min(1.0)
    return loss, {"distill": loss.detach()}
