"""Noise schedule, forward noising, training objective, DDIM sampler and classifier-free guidance."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from core.model import (
    FreeMotion,
    ModelConfig,
    cosine_schedule,
    ddim_sample,
    ddim_timesteps,
    guided_denoiser,
    guided_denoiser_unbatched,
    q_sample,
)
from core.model.diffusion import drop_people, drop_text
from tests.model_inputs import inputs, randomized


class Stats:
    mean = np.zeros(262, np.float32)
    std = np.ones(262, np.float32)


@pytest.fixture(scope="module")
def schedule():
    return cosine_schedule(1000)


@pytest.fixture
def model():
    return randomized(FreeMotion(ModelConfig.tiny()))


def test_schedule_key_values(schedule):
    assert schedule.num_steps == 1000
    assert schedule.betas[0].item() == pytest.approx(4.13e-5, rel=1e-3)
    assert schedule.betas[-1].item() == 0.999
    assert schedule.alphas_cumprod[0].item() == pytest.approx(0.99996, abs=2e-6)
    assert schedule.alphas_cumprod[699].item() == pytest.approx(0.2031, abs=1e-4)
    assert schedule.alphas_cumprod[980].item() == pytest.approx(8.77e-4, rel=1e-3)
    assert schedule.alphas_cumprod[999].item() == pytest.approx(2.4e-9, rel=0.02)
    assert (schedule.betas > 0).all() and (schedule.alphas_cumprod.diff() < 0).all()


def test_q_sample_mixes_signal_and_noise(schedule):
    x0, noise = torch.randn(2, 5, 262), torch.randn(2, 5, 262)
    t = torch.tensor([0, 699])
    x_t = q_sample(schedule, x0, t, noise)
    a = 0.20312147
    assert torch.allclose(x_t[1], math.sqrt(a) * x0[1] + math.sqrt(1 - a) * noise[1], atol=1e-5)
    assert (x_t[0] - x0[0]).abs().max() < 0.05


def test_ddim_timesteps():
    kept = ddim_timesteps(1000, 50)
    assert kept[:3] == [980, 960, 940] and kept[-1] == 0 and len(kept) == 50
    assert ddim_timesteps(1000, 1000) == list(range(999, -1, -1))
    assert len(set(ddim_timesteps(1000, 30))) == 30
    with pytest.raises(ValueError):
        ddim_timesteps(1000, 0)


def test_ddim_with_a_perfect_denoiser_returns_its_answer(schedule):
    target = torch.randn(2, 8, 262)
    seen = []

    def denoise(x, t):
        seen.append(int(t[0]))
        return target

    out = ddim_sample(denoise, schedule, torch.randn(2, 8, 262), steps=10)
    assert torch.allclose(out, target)
    assert seen == ddim_timesteps(1000, 10)


def test_ddim_step_follows_the_formula(schedule):
    """The x_t passed to the second call is √ᾱ_prev·x̂0 + √(1−ᾱ_prev)·ε̂ (η = 0)."""
    noise, x0 = torch.randn(1, 4, 262), torch.randn(1, 4, 262)
    inputs_seen = []

    def denoise(x, t):
        inputs_seen.append(x)
        return x0

    ddim_sample(denoise, schedule, noise, steps=50)
    a_t, a_prev = schedule.alphas_cumprod[980].item(), schedule.alphas_cumprod[960].item()
    eps = (noise - math.sqrt(a_t) * x0) / math.sqrt(1 - a_t)
    assert torch.allclose(inputs_seen[1], math.sqrt(a_prev) * x0 + math.sqrt(1 - a_prev) * eps, atol=1e-5)


def test_callback_and_hook(schedule):
    calls, hooked = [], []

    def hook(x0, i, t):
        hooked.append((i, t))
        return torch.zeros_like(x0)

    out = ddim_sample(
        lambda x, t: x + 1,
        schedule,
        torch.randn(1, 3, 262),
        steps=5,
        callback=lambda i, n, x0: calls.append((i, n)),
        x0_hook=hook,
    )
    assert calls == [(i, 5) for i in range(5)]
    assert hooked == list(enumerate(ddim_timesteps(1000, 5)))
    assert torch.equal(out, torch.zeros(1, 3, 262))


def test_a_raising_callback_stops_within_one_step(schedule):
    calls = []

    class Stop(Exception):
        pass

    def callback(i, n, x0):
        if i == 3:
            raise Stop

    def denoise(x, t):
        calls.append(t)
        return x

    with pytest.raises(Stop):
        ddim_sample(denoise, schedule, torch.randn(1, 3, 262), steps=50, callback=callback)
    assert len(calls) == 4


@pytest.mark.parametrize("P", [0, 2])
def test_batched_guidance_equals_two_passes(model, schedule, P):
    x, t, text, mask, cond, cond_mask = inputs(model.config, P)
    kwargs = {"mask": mask, "cond": cond, "cond_mask": cond_mask}
    with torch.no_grad():
        batched = guided_denoiser(model, text, 3.5, **kwargs)(x, t)
        separate = guided_denoiser_unbatched(model, text, 3.5, **kwargs)(x, t)
        conditional = model(x, t, text, mask, cond, cond_mask)
        unconditional = model(x, t, torch.zeros_like(text), mask, cond, cond_mask)

    # Equal to float32 rounding of the largest values: a batch of two may take other matmul kernels
    # than a batch of one (outputs up to about 90 here differ by up to 5e-5 on a CPU without AMX).
    def close(a, b):
        return float((a - b).abs().max()) <= 2e-6 * float(b.abs().max()) + 1e-6

    assert close(batched, separate)
    assert close(batched, 3.5 * conditional - 2.5 * unconditional)
    assert close(guided_denoiser(model, text, 1.0, **kwargs)(x, t), conditional)


def sample(model, schedule, seed, eta=0.0):
    x, _, text, mask, cond, cond_mask = inputs(model.config, 1)
    g = torch.Generator().manual_seed(seed)
    noise = torch.randn(x.shape, generator=g)
    denoise = guided_denoiser(model, text, 3.5, mask=mask, cond=cond, cond_mask=cond_mask)
    return ddim_sample(denoise, schedule, noise, steps=5, eta=eta, generator=g)


@pytest.mark.parametrize("eta", [0.0, 0.5])
def test_same_seed_same_sample(model, schedule, eta):
    a, b = sample(model, schedule, 7, eta), sample(model, schedule, 7, eta)
    assert torch.equal(a, b) and torch.isfinite(a).all()
    assert not torch.allclose(a, sample(model, schedule, 8, eta))


def test_dropouts():
    text = torch.ones(1000, 4)
    assert torch.equal(drop_text(text, 0.0), text) and drop_text(text, 1.0).abs().sum() == 0
    kept = (drop_text(text, 0.1)[:, 0] > 0).float().mean().item()
    assert 0.85 < kept < 0.95
    mask = torch.ones(500, 3, 7, dtype=torch.bool)
    dropped = drop_people(mask, 0.1)
    per_person = dropped.any(-1)
    assert torch.equal(dropped, per_person[..., None].expand_as(dropped))  # a person is hidden whole
    assert 0.85 < per_person.float().mean().item() < 0.95
    assert not drop_people(mask, 1.0).any()


@pytest.mark.parametrize("stage", [1, 2])
def test_training_loss(stage):
    model = randomized(FreeMotion(ModelConfig.tiny(dropout=0.0)))
    x, _, text, mask, cond, cond_mask = inputs(model.config, 1)
    batch = {"motion": x, "mask": mask, "text": text, "cond": cond, "cond_mask": cond_mask}
    model.set_stage(stage)
    model.train()
    total, terms = model.training_loss(batch, stage, Stats(), generator=torch.Generator().manual_seed(0))
    again, _ = model.training_loss(batch, stage, Stats(), generator=torch.Generator().manual_seed(0))
    expected = {"simple", "vel", "bone", "foot", "contact"} | ({"dm", "ja", "ro"} if stage == 2 else set())
    assert set(terms) == expected
    assert torch.isfinite(total) and total.item() > 0
    weights = model.config.loss_weights
    assert total.item() == pytest.approx(sum(weights[k] * v.item() for k, v in terms.items()), rel=1e-5)
    total.backward()
    assert all(torch.isfinite(p.grad).all() for p in model.stage_parameters(stage) if p.grad is not None)
    assert torch.equal(again, total)  # the generator drives t, noise and both dropouts


def test_training_loss_rejects_bad_requests(model):
    x, _, text, mask, _, _ = inputs(model.config, 1)
    with pytest.raises(KeyError):
        model.training_loss({"motion": x, "mask": mask, "text": text}, 2, Stats())
    with pytest.raises(ValueError):
        model.training_loss({"motion": x, "mask": mask, "text": text}, 3, Stats())


class _Split(torch.nn.Module):
    """A denoiser whose text changes its prediction by a smooth offset plus frame-to-frame noise."""

    def forward(self, x, t, text, mask=None):
        T = x.shape[1]
        wobble = torch.tensor([(-1.0) ** k for k in range(T)])[None, :, None]
        conditioned = (text.abs().sum(-1) > 0).float()[:, None, None]
        return x + conditioned * (0.5 + 0.2 * wobble)


def test_smoothed_guidance_keeps_the_texts_smooth_effect_and_not_its_frame_noise():
    x = torch.zeros(1, 40, 3)
    t = torch.zeros(1, dtype=torch.long)
    text = torch.ones(1, 8)
    mask = torch.ones(1, 40, dtype=torch.bool)
    plain = guided_denoiser(_Split(), text, 3.5, mask=mask)(x, t)
    smooth = guided_denoiser(_Split(), text, 3.5, 3.0, mask=mask)(x, t)
    wobble = torch.tensor([(-1.0) ** k for k in range(40)])[None, :, None]
    torch.testing.assert_close(plain, 3.5 * (0.5 + 0.2 * wobble).expand(1, 40, 3))
    # smoothed: the conditional prediction plus the guidance's smooth part, 2.5 × 0.5
    expected = (0.5 + 0.2 * wobble) + 2.5 * 0.5
    assert (smooth - expected).abs()[:, 3:-3].max() < 0.02
    assert torch.allclose(guided_denoiser(_Split(), text, 1.0, 3.0, mask=mask)(x, t), _Split()(x, t, text))


def test_smoothed_guidance_ignores_frames_outside_the_mask():
    x = torch.zeros(1, 20, 2)
    x[:, 10:] = 100.0  # padding: a model's prediction there is anything
    t = torch.zeros(1, dtype=torch.long)
    mask = torch.zeros(1, 20, dtype=torch.bool)
    mask[:, :10] = True

    def model(x, t, text, mask=None):
        return x * (text.abs().sum(-1) > 0).float()[:, None, None]

    out = guided_denoiser(model, torch.ones(1, 4), 2.0, 3.0, mask=mask)(x, t)
    torch.testing.assert_close(out[:, :10], torch.zeros(1, 10, 2))


def test_guidance_smoothing_averages_each_frames_valid_neighbours():
    """smoothed_over_time: a Gaussian of σ frames cut at 3σ, over the frames of the mask only (a
    padded frame and the clip's ends take no part), checked against the sums written out."""
    from core.model.sampler import smoothed_over_time

    g = torch.Generator().manual_seed(0)
    x = torch.randn(2, 40, 5, generator=g)
    mask = torch.ones(2, 40, dtype=torch.bool)
    mask[1, 31:] = False
    sigma, r = 2.0, 6
    out = smoothed_over_time(x, sigma, mask)
    for b in range(2):
        for t in range(40):
            s = [u for u in range(max(0, t - r), min(40, t + r + 1)) if mask[b, u]]
            w = torch.tensor([math.exp(-0.5 * ((u - t) / sigma) ** 2) for u in s])
            expected = (w[:, None] * x[b, s]).sum(0) / w.sum() if s else torch.zeros(5)
            torch.testing.assert_close(out[b, t], expected, rtol=1e-5, atol=1e-6)
    assert smoothed_over_time(x, 0.0, mask) is x
