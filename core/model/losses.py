"""Training losses (reference §2.8), with the inherited off-by-one fixed.

Geometric terms work on global joint positions in metres (dims 0..65 denormalised) and use the
"mix-masked" reduction: a per-frame value is averaged over the valid frames of each sample, then
over the samples whose timestep is at most t_bar. Differences from the official code, on purpose:
* a forward difference counts only where both of its frames are valid (the official mask also
  counted the last valid frame against the zero padding);
* ``simple`` is the target's masked MSE in both stages (the official stage 2 halves it by counting
  the clean condition rows in the denominator);
* RO uses the same t_bar-gated reduction as the other geometric terms (the official one is a
  global mean whose timestep mask has no effect).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ..layout import CONTACTS, NUM_JOINTS, POSITIONS
from ..skeleton import BONES, FOOT_HEIGHT_THRESHOLDS, FOOT_JOINTS, FOOT_VELOCITY_THRESHOLD

EPS = 1e-7
# The planted-foot loss counts only samples of at most this many diffusion steps of noise: weighted
# 50 over every t <= t_bar, where the prediction is a blur whose feet cannot be still, it stayed at
# its first value and doubled validation FID (64 -> 150 in 3000 steps).
PLANTED_T_MAX = 200
DM_THRESHOLD = 1.0  # metres: distance-map pairs counted where the prediction is this close
JA_THRESHOLD = 0.1  # metres: joint pairs in contact in the ground truth
LEFT_HIP, RIGHT_HIP = 1, 2
EXACT = "donot_use_mm_for_euclid_dist"  # no cancellation error, finite gradients at distance 0


def denormalized(x: torch.Tensor, normalizer, dims: slice) -> torch.Tensor:
    """The feature dims ``dims`` of normalised features [..., 262], in their own units."""
    mean = torch.as_tensor(normalizer.mean, dtype=x.dtype, device=x.device)[dims]
    std = torch.as_tensor(normalizer.std, dtype=x.dtype, device=x.device)[dims]
    return x[..., dims] * std + mean


def joints(x: torch.Tensor, normalizer) -> torch.Tensor:
    """Global joint positions [..., T, 22, 3] in metres from normalised features [..., T, 262]."""
    return denormalized(x, normalizer, POSITIONS).unflatten(-1, (NUM_JOINTS, 3))


def mix_reduce(value: torch.Tensor, mask: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """value, mask [B, ...] per frame; weight [B]. Masked mean per sample, then weighted mean."""
    mask = mask.to(value.dtype)
    per_sample = (value * mask).flatten(1).sum(1) / (mask.flatten(1).sum(1) + EPS)
    weight = weight.to(value.dtype)
    return (per_sample * weight).sum() / (weight.sum() + EPS)


def pair_mask(mask: torch.Tensor) -> torch.Tensor:
    """Valid forward differences: frames t and t+1 both valid. [B, T] -> [B, T-1]."""
    return mask[:, 1:] & mask[:, :-1]


def simple_loss(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Masked MSE over the 262 normalised features, all timesteps."""
    m = mask.to(pred.dtype)
    return (((pred - gt) ** 2).mean(-1) * m).sum() / (m.sum() + EPS)


def velocity_loss(pj, gj, mask, weight):
    """pj, gj [B, T, 22, 3] predicted / true joints."""
    dp, dg = pj[:, 1:] - pj[:, :-1], gj[:, 1:] - gj[:, :-1]
    return mix_reduce(((dp - dg) ** 2).mean((-1, -2)), pair_mask(mask), weight)


def bone_length_loss(pj, gj, mask, weight):
    parent, child = (list(i) for i in zip(*BONES))
    lp = (pj[..., parent, :] - pj[..., child, :]).norm(dim=-1)
    lg = (gj[..., parent, :] - gj[..., child, :]).norm(dim=-1)
    return mix_reduce(((lp - lg) ** 2).mean(-1), mask, weight)


def foot_contact_loss(pj, mask, weight):
    """Foot speed where the prediction itself says the foot is planted (slow and low)."""
    feet = list(FOOT_JOINTS)
    vel = pj[:, 1:, feet] - pj[:, :-1, feet]  # [B, T-1, 4, 3]
    height = pj[:, :-1, feet, 1]
    thresholds = torch.tensor(FOOT_HEIGHT_THRESHOLDS, dtype=pj.dtype, device=pj.device)
    contact = (((vel**2).sum(-1) < FOOT_VELOCITY_THRESHOLD) & (height < thresholds)).to(pj.dtype).detach()
    per_frame = ((vel**2).mean(-1) * contact).sum(-1) / (contact.sum(-1) + EPS)
    return mix_reduce(per_frame, pair_mask(mask), weight)


def planted_foot_loss(pred, gt, mask, weight, normalizer):
    """Predicted foot speed (squared, metres a frame) where the data says the foot is down: the
    contact channels of ``gt`` (normalised) in ``FOOT_JOINTS`` order. ``weight`` [B] says which
    samples count: those of little noise (``PLANTED_T_MAX``), where the prediction is sharp."""
    pj = joints(pred, normalizer)
    down = (denormalized(gt[:, :-1], normalizer, CONTACTS) > 0.5).to(pj.dtype)  # [B, T-1, 4]
    feet = list(FOOT_JOINTS)
    vel = pj[:, 1:, feet] - pj[:, :-1, feet]
    per_frame = ((vel**2).sum(-1) * down).sum(-1)
    return mix_reduce(per_frame, pair_mask(mask), weight)


def target_losses(pred, gt, mask, weight, normalizer) -> dict[str, torch.Tensor]:
    """simple, vel, bone, foot for the target person. pred, gt [B,T,262] normalised; mask [B,T] bool;
    weight [B] (1 where t <= t_bar)."""
    pj, gj = joints(pred, normalizer), joints(gt, normalizer)
    return {
        "simple": simple_loss(pred, gt, mask),
        "vel": velocity_loss(pj, gj, mask, weight),
        "bone": bone_length_loss(pj, gj, mask, weight),
        "foot": foot_contact_loss(pj, mask, weight),
    }


def facing(j: torch.Tensor) -> torch.Tensor:
    """Ground-plane forward direction [..., 3] from the hips: up × (right hip − left hip)."""
    across = F.normalize(j[..., RIGHT_HIP, :] - j[..., LEFT_HIP, :], dim=-1)
    up = torch.zeros_like(across)
    up[..., 1] = 1.0
    return F.normalize(torch.cross(up, across, dim=-1), dim=-1)


def quaternion_between(v0: torch.Tensor, v1: torch.Tensor) -> torch.Tensor:
    """Unit quaternion (w, x, y, z) rotating v0 onto v1."""
    w = v0.norm(dim=-1, keepdim=True) * v1.norm(dim=-1, keepdim=True) + (v0 * v1).sum(-1, keepdim=True)
    return F.normalize(torch.cat([w, torch.cross(v0, v1, dim=-1)], dim=-1), dim=-1)


def distances(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Pairwise joint distances [..., 22, 22] between two poses [..., 22, 3]."""
    return torch.cdist(a.flatten(0, -3), b.flatten(0, -3), compute_mode=EXACT).unflatten(0, a.shape[:-2])


def interaction_losses(pred, gt, cond, mask, cond_mask, weight, normalizer) -> dict[str, torch.Tensor]:
    """DM, JA, RO between the target and each condition person (stage 2).

    pred, gt [B,T,262]; cond [B,P,T,262] normalised clean partners; mask [B,T]; cond_mask [B,P,T].
    """
    pj, gj = joints(pred, normalizer)[:, None], joints(gt, normalizer)[:, None]  # [B,1,T,22,3]
    cj = joints(cond, normalizer)  # [B,P,T,22,3]
    both = mask[:, None] & cond_mask  # [B,P,T]
    d_pred, d_gt = distances(pj.expand_as(cj), cj), distances(gj.expand_as(cj), cj)  # [B,P,T,22,22]

    near = (d_pred < DM_THRESHOLD).to(pred.dtype).detach()
    dm = (near * (d_pred - d_gt) ** 2).sum((-1, -2)) / (near.sum((-1, -2)) + EPS)
    touch = (d_gt < JA_THRESHOLD).to(pred.dtype)
    ja = (touch * d_pred**2).sum((-1, -2)) / (touch.sum((-1, -2)) + EPS)

    f_cond = facing(cj)
    q_pred = quaternion_between(facing(pj).expand_as(f_cond), f_cond)
    q_gt = quaternion_between(facing(gj).expand_as(f_cond), f_cond)
    ro = ((q_pred - q_gt)[..., [0, 2]] ** 2).mean(-1)  # the w and y components
    return {
        "dm": mix_reduce(dm, both, weight),
        "ja": mix_reduce(ja, both, weight),
        "ro": mix_reduce(ro, both, weight),
    }
