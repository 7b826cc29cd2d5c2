"""DPM-Solver++(2M), measured against DDIM at few steps: on Gaussian data, whose exact denoiser
is known."""

from __future__ import annotations

import math

import pytest
import torch

from core.model import cosine_schedule
from core.model.sampler import (
    SAMPLERS,
    ddim_sample,
    ddim_timesteps,
    dpm_solver_sample,
)


@pytest.fixture(scope="module")
def schedule():
    return cosine_schedule(1000)


def gaussian_denoiser(schedule, mean: float, std: float):
    """The exact E[x0 | x_t] of data x0 ~ N(mean, std²): what a perfectly trained x0 network
    predicts for such data."""
    alphas = schedule.alphas_cumprod

    def denoise(x, t):
        a = float(alphas[int(t[0])])
        alpha, var = math.sqrt(a), 1 - a
        gain = alpha * std**2 / (a * std**2 + var)
        return mean + gain * (x - alpha * mean)

    return denoise


@pytest.mark.parametrize("steps", [8, 12, 16])
def test_few_steps_reproduce_the_data_distribution(schedule, steps):
    # Samples of N(2, 0.5²) from standard noise, with fresh noise each step (the product's η = 1):
    # the spread must come out right in a handful of steps, closer than DDIM's with the same
    # network calls and the same noise.
    mean, std = 2.0, 0.5
    denoise = gaussian_denoiser(schedule, mean, std)
    noise = torch.randn(1, 20000, 1, generator=torch.Generator().manual_seed(0), dtype=torch.float64)

    def run(sample):
        g = torch.Generator().manual_seed(1)
        return sample(denoise, schedule, noise, steps=steps, eta=1.0, generator=g)

    fast, ddim = run(dpm_solver_sample), run(ddim_sample)
    assert float(fast.mean()) == pytest.approx(mean, abs=0.02)
    assert float(fast.std()) == pytest.approx(std, rel=0.08)
    assert abs(float(fast.std()) - std) < abs(float(ddim.std()) - std)


def test_deterministic_form_spreads_closer_than_ddim(schedule):
    denoise = gaussian_denoiser(schedule, 0.0, 1.0)
    noise = torch.randn(1, 20000, 1, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    fast = dpm_solver_sample(denoise, schedule, noise, steps=8)
    ddim = ddim_sample(denoise, schedule, noise, steps=8)
    assert float(fast.std()) == pytest.approx(1.0, rel=0.05)
    assert float(ddim.std()) < 0.9


def test_stochastic_form_is_seeded(schedule):
    denoise = gaussian_denoiser(schedule, -1.0, 0.8)
    noise = torch.randn(1, 1000, 1, generator=torch.Generator().manual_seed(1), dtype=torch.float64)

    def run(seed):
        g = torch.Generator().manual_seed(seed)
        return dpm_solver_sample(denoise, schedule, noise, steps=12, eta=1.0, generator=g)

    a, b, c = run(3), run(3), run(4)
    assert torch.equal(a, b) and not torch.equal(a, c)


def test_hook_and_callback_see_every_call_and_the_hook_decides_the_result(schedule):
    seen, hooked = [], []

    def denoise(x, t):
        return torch.zeros_like(x)

    def hook(x0, i, t):
        hooked.append((i, t))
        return x0 + 1.0 if i == 5 else x0

    def callback(i, n, x0):
        seen.append((i, n))

    out = dpm_solver_sample(denoise, schedule, torch.randn(1, 4, 3), steps=6, callback=callback, x0_hook=hook)
    assert seen == [(i, 6) for i in range(6)]
    assert [t for _, t in hooked] == ddim_timesteps(1000, 6)
    assert torch.equal(out, torch.ones(1, 4, 3))


def test_a_raising_callback_stops_the_solver_within_one_step(schedule):
    calls = []

    def denoise(x, t):
        calls.append(int(t[0]))
        return torch.zeros_like(x)

    def callback(i, n, x0):
        if i == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        dpm_solver_sample(denoise, schedule, torch.randn(1, 3, 2), steps=8, callback=callback)
    assert len(calls) == 3


def test_both_samplers_are_named():
    assert set(SAMPLERS) == {"ddim", "dpm++2m"}
