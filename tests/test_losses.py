"""Training losses on synthetic two-person motion built from the rest skeleton."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from core.model.losses import interaction_losses, joints, mix_reduce, target_losses
from core.skeleton import rest_pelvis_height, rest_positions

T = 10
ALL = torch.ones(1, dtype=torch.bool)  # t <= t_bar for the one sample


class Stats:
    def __init__(self):
        rng = np.random.default_rng(0)
        self.mean = rng.normal(size=262).astype(np.float32)
        self.std = rng.uniform(0.2, 1.0, size=262).astype(np.float32)


STATS = Stats()


def y_rotation(angle: float) -> torch.Tensor:
    c, s = math.cos(angle), math.sin(angle)
    return torch.tensor([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def person(offset=(0.0, 0.0, 0.0), heading=0.0, speed=0.1, lift=0.0) -> torch.Tensor:
    """Normalised features [1, T, 262] of a T-pose standing on the ground (toes at y = 0), turned by
    ``heading``, moving along +x by ``speed`` metres per frame; non-position dims are random."""
    rest = torch.tensor(rest_positions(), dtype=torch.float32)
    rest[:, 1] -= rest[:, 1].min() - lift
    pose = rest @ y_rotation(heading).T + torch.tensor(offset)
    frames = torch.arange(T, dtype=torch.float32)[:, None, None] * torch.tensor([speed, 0.0, 0.0])
    feats = torch.randn(T, 262, generator=torch.Generator().manual_seed(3))
    feats[:, :66] = (pose + frames).reshape(T, 66)
    feats[:, 258:262] = float(speed == 0 and lift == 0)  # the data's contacts: down where still and low
    return ((feats - torch.as_tensor(STATS.mean)) / torch.as_tensor(STATS.std))[None]


def all_losses(pred, gt, cond, mask=None, weight=ALL):
    mask = torch.ones(1, T, dtype=torch.bool) if mask is None else mask
    cond_mask = mask[:, None].repeat(1, cond.shape[1], 1)
    return {
        **target_losses(pred, gt, mask, weight, STATS),
        **interaction_losses(pred, gt, cond, mask, cond_mask, weight, STATS),
    }


@pytest.fixture
def pair():
    """Person A at the origin facing +z, person B 0.6 m in front facing A (no joints within 0.1 m)."""
    return person(), person(offset=(0.0, 0.0, 0.6), heading=math.pi)[:, None]


def test_joints_denormalise_positions():
    j = joints(person(offset=(1.0, 0.0, 2.0)), STATS)
    assert j.shape == (1, T, 22, 3)
    assert torch.allclose(j[0, 0, 0], torch.tensor([1.0, rest_pelvis_height(), 2.0]), atol=1e-5)


def test_all_terms_vanish_when_the_prediction_is_the_truth(pair):
    gt, cond = pair
    losses = all_losses(gt.clone(), gt, cond)
    assert set(losses) == {"simple", "vel", "bone", "foot", "dm", "ja", "ro"}
    for name, value in losses.items():
        assert value.item() == pytest.approx(0.0, abs=1e-9), name


def test_terms_grow_when_the_prediction_is_wrong(pair):
    gt, cond = pair
    noisy = gt + 0.3 * torch.randn(gt.shape, generator=torch.Generator().manual_seed(5))
    losses = all_losses(noisy, gt, cond)
    for name in ("simple", "vel", "bone", "dm", "ro"):
        assert losses[name].item() > 0, name

    turned = person(heading=0.5)  # same place, facing 29° off
    losses = all_losses(turned, gt, cond)
    assert losses["ro"].item() > 0 and losses["dm"].item() > 0
    assert losses["bone"].item() == pytest.approx(0.0, abs=1e-9)  # a rotation keeps bone lengths
    assert losses["vel"].item() == pytest.approx(0.0, abs=1e-9)  # and this one is the same every frame


def test_foot_contact_penalises_planted_feet_that_slide(pair):
    gt, cond = pair
    sliding = person(speed=0.01)  # slow (0.01² < 0.001) and on the ground: planted, yet moving
    assert all_losses(sliding, gt, cond)["foot"].item() > 0
    assert all_losses(person(speed=0.01, lift=0.3), gt, cond)["foot"].item() == 0  # in the air
    assert all_losses(person(speed=0.0), gt, cond)["foot"].item() == 0  # planted and still


def test_planted_foot_loss_sees_the_slides_the_predictions_own_contacts_miss():
    from core.model.losses import planted_foot_loss

    standing = person(speed=0.0)  # the data: feet down, still
    cond = person(offset=(0.0, 0.0, 0.6), heading=math.pi)[:, None]
    sliding = person(speed=0.05)  # 5 cm a frame: too fast for the prediction's own contact rule
    mask = torch.ones(1, T, dtype=torch.bool)

    def planted(pred, gt, weight=ALL):
        return planted_foot_loss(pred, gt, mask, weight, STATS).item()

    assert all_losses(sliding, standing, cond)["foot"].item() == 0  # InterGen's term: a step
    assert planted(sliding, standing) == pytest.approx(4 * 0.05**2, rel=1e-4)  # four feet sliding
    assert planted(sliding, standing, ~ALL) == 0  # a sample of much noise does not count
    assert planted(standing.clone(), standing) == 0
    assert planted(sliding, person(speed=0.1)) == 0  # the data steps too


def test_joint_affinity_pulls_touching_joints_together():
    """JA compares predicted distances with 0 where the truth touches, so it is not zero at pred == gt."""
    gt = person()
    close = person(offset=(0.0, 0.0, 0.05))[:, None]  # every joint 5 cm from its twin
    assert all_losses(gt.clone(), gt, close)["ja"].item() > 0
    assert all_losses(gt.clone(), gt, close)["dm"].item() == pytest.approx(0.0, abs=1e-9)


def test_padding_frames_are_never_compared(pair):
    """Differences across the last valid frame and the padding count for nothing (the official mask
    compared the last valid frame with the zero padding)."""
    gt, cond = pair
    mask = torch.ones(1, T, dtype=torch.bool)
    mask[:, 7:] = False
    pred, gt, cond = gt.clone(), gt.clone(), cond.clone()
    gt[:, 7:] = 0.0
    pred[:, 7:] = 10.0
    cond[:, :, 7:] = -3.0
    for name, value in all_losses(pred, gt, cond, mask).items():
        assert value.item() == pytest.approx(0.0, abs=1e-9), name


def test_geometric_terms_only_for_small_timesteps(pair):
    gt, cond = pair
    noisy = gt + 0.3 * torch.randn(gt.shape, generator=torch.Generator().manual_seed(5))
    losses = all_losses(noisy, gt, cond, weight=torch.zeros(1, dtype=torch.bool))
    assert losses["simple"].item() > 0
    assert all(v.item() == 0 for k, v in losses.items() if k != "simple")


def test_mix_reduce_averages_frames_then_samples():
    value = torch.tensor([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    mask = torch.tensor([[True, True, False], [True, False, False]])
    assert mix_reduce(value, mask, torch.tensor([True, True])).item() == pytest.approx(2.75)
    assert mix_reduce(value, mask, torch.tensor([True, False])).item() == pytest.approx(1.5)


def test_gradients_stay_finite_in_degenerate_poses(pair):
    """All joints in one point (no facing) and a prediction lying exactly on the partner."""
    gt, cond = pair
    collapsed = (
        (torch.zeros(1, T, 262) - torch.as_tensor(STATS.mean)) / torch.as_tensor(STATS.std)
    ).requires_grad_()
    on_partner = cond[:, 0].clone().requires_grad_()
    for pred in (collapsed, on_partner):
        total = sum(all_losses(pred, gt, cond).values())
        total.backward()
        assert torch.isfinite(total) and torch.isfinite(pred.grad).all()
