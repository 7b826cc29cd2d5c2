"""Implicit spatial control: the control branch, its config and checkpoints, stage 3 and generation."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from core import generate, layout, motion
from core.data.dataset import Cache, collate
from core.data.hints import HintMotionDataset, random_hint_mask
from core.model import FreeMotion, ModelConfig, load_checkpoint, save_checkpoint
from core.model.config import LATER_FIELDS
from core.model.control import ControlSignal
from core.model.implicit import CONTROL_JOINTS, HINT_DIM, HintBlock, hint_error, hint_from_signal
from core.scene import CheckpointMismatch, PersonSpec, SamplerSettings, SceneRequest
from core.skeleton import REST_OFFSETS
from core.text import MODEL_ID

B, T = 2, 12
# The config fields of every checkpoint written before the control branch existed.
OLD_FIELDS = {
    "input_dim", "latent_dim", "num_layers", "num_heads", "ff_size", "dropout", "text_dim", "max_len",
    "diffusion_steps", "t_bar", "cfg_scale", "text_drop", "cond_drop", "loss_weights",
}  # fmt: skip


def randomized(module: torch.nn.Module, seed: int = 0, scale: float = 0.2) -> torch.nn.Module:
    """Every parameter random (zero-inits included), so every path shows in the output."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * scale)
    return module.eval()


def inputs(config: ModelConfig, P: int, seed: int = 1):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(B, T, config.input_dim, generator=g)
    t = torch.tensor([3, 650])
    text = torch.randn(B, config.text_dim, generator=g)
    mask = torch.ones(B, T, dtype=torch.bool)
    mask[1, 9:] = False  # the second sample is shorter
    cond = torch.randn(B, P, T, config.input_dim, generator=g)
    return x, t, text, mask, cond, mask[:, None].repeat(1, P, 1)


def pelvis_hint(seed: int = 2):
    """A pelvis x/z hint on every other frame of both samples."""
    g = torch.Generator().manual_seed(seed)
    hint_mask = torch.zeros(B, T, HINT_DIM, dtype=torch.bool)
    hint_mask[:, ::2, [0, 2]] = True
    return torch.randn(B, T, HINT_DIM, generator=g) * hint_mask, hint_mask


class Stats:
    def __init__(self, dim=262):
        rng = np.random.default_rng(0)
        self.mean = rng.normal(size=dim).astype(np.float32)
        self.std = rng.uniform(0.1, 1.0, size=dim).astype(np.float32)


# --- the model -------------------------------------------------------------------------------


def test_without_the_branch_the_state_dict_and_config_are_todays():
    plain = FreeMotion(ModelConfig.tiny())
    branch = FreeMotion(ModelConfig.tiny(control_branch=True))
    assert {k.split(".")[0] for k in plain.state_dict()} == {"generation", "interaction", "zero_linear"}
    extra = branch.state_dict().keys() - plain.state_dict().keys()
    assert plain.state_dict().keys() <= branch.state_dict().keys()
    assert {k.split(".")[0] for k in extra} == {"spatial", "input_hint_block", "spatial_zero_linear"}
    assert not any(k.startswith("spatial.out.") for k in extra)  # the branch has no output layer
    assert set(ModelConfig.small().to_dict()) == OLD_FIELDS
    assert branch.config.to_dict()["control_branch"] is True


@pytest.mark.parametrize("P", [0, 1])
def test_the_branch_at_initialisation_leaves_the_output_unchanged(P):
    config = ModelConfig.tiny(control_branch=True)
    model = randomized(FreeMotion(config))  # the branch and its zero layers random too
    model.init_spatial_from_generation()
    generation = model.generation.state_dict()
    for k, v in model.spatial.state_dict().items():
        assert torch.equal(v, generation[k]), k
    x, t, text, mask, cond, cond_mask = inputs(config, P)
    hint, hint_mask = pelvis_hint()
    with torch.no_grad():
        free = model(x, t, text, mask, cond, cond_mask)
        assert free.abs().sum() > 0
        assert torch.equal(model(x, t, text, mask, cond, cond_mask, hint, hint_mask), free)

        # Adding a branch to a trained model changes nothing either.
        plain = randomized(FreeMotion(ModelConfig.tiny()), seed=3)
        extended = plain.with_control_branch().eval()
        assert extended.config.control_branch and not plain.config.control_branch
        assert torch.equal(
            extended(x, t, text, mask, cond, cond_mask, hint, hint_mask), plain(x, t, text, mask, cond, cond_mask)
        )


@pytest.mark.parametrize("P", [0, 1])
def test_no_controlled_frame_gives_exactly_the_uncontrolled_result(P):
    config = ModelConfig.tiny(control_branch=True)
    model = randomized(FreeMotion(config))
    x, t, text, mask, cond, cond_mask = inputs(config, P)
    hint, hint_mask = pelvis_hint()
    with torch.no_grad():
        free = model(x, t, text, mask, cond, cond_mask)
        assert torch.equal(model(x, t, text, mask, cond, cond_mask, hint, torch.zeros_like(hint_mask)), free)
        # One sample controlled, the other empty or controlled only on its padding.
        partial = hint_mask.clone()
        partial[1] = False
        partial[1, 10:, 0] = True
        out = model(x, t, text, mask, cond, cond_mask, hint, partial)
        assert torch.equal(out[1], free[1])
        assert not torch.allclose(out[0], free[0], atol=1e-3)  # the branch does act where controlled


def test_hint_block_is_zero_on_frames_without_a_hint():
    block = randomized(HintBlock(16))
    hint, hint_mask = pelvis_hint()
    out = block(hint, hint_mask)
    assert out.shape == (B, T, 16)
    assert torch.equal(out[:, 1::2], torch.zeros_like(out[:, 1::2]))
    assert out[:, ::2].abs().min() > 0
    # "x, z controlled, y free" differs from "x, y, z controlled with y at the mean" (y = 0).
    with_y = hint_mask.clone()
    with_y[..., 1] = hint_mask[..., 0]
    assert not torch.allclose(block(hint, with_y), out)


def test_a_control_for_a_model_without_the_branch_is_refused():
    config = ModelConfig.tiny()
    x, t, text, mask, _, _ = inputs(config, 0)
    hint, hint_mask = pelvis_hint()
    with pytest.raises(ValueError, match="no spatial control branch"):
        FreeMotion(config)(x, t, text, mask, hint=hint, hint_mask=hint_mask)


# --- config and checkpoints --------------------------------------------------------------------


def test_old_configs_load_and_strictness_stays():
    old = {k: v for k, v in ModelConfig.small().to_dict().items() if k in OLD_FIELDS}
    config = ModelConfig.from_dict(json.loads(json.dumps(old)))
    assert config == ModelConfig.small() and config.control_branch is False and config.hint_drop == 0.1
    new = ModelConfig.tiny(control_branch=True, hint_drop=0.2)
    assert ModelConfig.from_dict(json.loads(json.dumps(new.to_dict()))) == new
    with pytest.raises(ValueError, match="unknown"):
        ModelConfig.from_dict({**old, "spatial_branch": True})
    with pytest.raises(ValueError, match="missing"):
        ModelConfig.from_dict({k: v for k, v in old.items() if k != "ff_size"})
    assert set(LATER_FIELDS).isdisjoint(OLD_FIELDS)
    with pytest.raises(ValueError):
        ModelConfig(hint_drop=1.5)


def test_an_old_checkpoint_loads_without_a_branch(tmp_path):
    model = randomized(FreeMotion(ModelConfig.tiny()))
    save_checkpoint(tmp_path / "old", model, Stats(), "minilm-test", {"stage": 2})
    header = json.loads((tmp_path / "old.json").read_text())
    assert set(header["config"]) == OLD_FIELDS  # what the code before the branch wrote and reads
    ck = load_checkpoint(tmp_path / "old")
    assert not ck.model.has_control_branch
    args = inputs(ck.config, 1)
    with torch.no_grad():
        assert torch.equal(ck.model(*args), model(*args))


def test_a_control_branch_checkpoint_round_trips(tmp_path):
    config = ModelConfig.tiny(control_branch=True)
    model = randomized(FreeMotion(config))
    save_checkpoint(tmp_path / "ckpt", model, Stats(), "minilm-test", {"stage": 3})
    ck = load_checkpoint(tmp_path / "ckpt", expected=config)
    assert ck.config == config and ck.metadata == {"stage": 3}
    x, t, text, mask, cond, cond_mask = inputs(config, 1)
    hint, hint_mask = pelvis_hint()
    with torch.no_grad():
        for args in ((x, t, text, mask), (x, t, text, mask, cond, cond_mask, hint, hint_mask)):
            assert torch.equal(ck.model(*args), model(*args))

    # Branch weights beside a config that has no branch: refused, naming the extra tensors.
    header = json.loads((tmp_path / "ckpt.json").read_text())
    del header["config"]["control_branch"]
    (tmp_path / "ckpt.json").write_text(json.dumps(header))
    with pytest.raises(CheckpointMismatch, match="unexpected input_hint_block"):
        load_checkpoint(tmp_path / "ckpt")


# --- stage 3 -----------------------------------------------------------------------------------


def test_stage_three_trains_only_the_branch():
    model = FreeMotion(ModelConfig.tiny(control_branch=True))
    model.set_stage(3)
    model.train()
    assert not model.generation.training and not model.interaction.training and model.spatial.training
    trained = {id(p) for n in ("spatial", "input_hint_block", "spatial_zero_linear") for p in getattr(model, n).parameters()}
    assert {id(p) for p in model.parameters() if p.requires_grad} == trained
    model.set_stage(1)
    model.train()
    assert model.generation.training and not model.spatial.parameters().__next__().requires_grad
    with pytest.raises(ValueError, match="control branch"):
        FreeMotion(ModelConfig.tiny()).set_stage(3)


def synthetic_batch(config: ModelConfig, n: int = 8, frames: int = 16, seed: int = 0) -> dict:
    """Smooth random motions, each far from the others, with random hints as stage 3 draws them."""
    g = torch.Generator().manual_seed(seed)
    rng = np.random.default_rng(seed)
    base = torch.randn(n, 1, config.input_dim, generator=g)
    drift = torch.randn(n, 1, config.input_dim, generator=g) * torch.linspace(-1, 1, frames)[:, None]
    return {
        "motion": base + drift,
        "mask": torch.ones(n, frames, dtype=torch.bool),
        "text": torch.randn(n, config.text_dim, generator=g),
        "hint_mask": torch.from_numpy(np.stack([random_hint_mask(rng, frames) for _ in range(n)])),
    }


def evaluate_hint_error(model, batch, stats) -> float:
    """Hint error of x̂0 at fixed noise levels and noise (the branch sees the full hint)."""
    g = torch.Generator().manual_seed(123)
    x0, mask, text, hint_mask = batch["motion"], batch["mask"], batch["text"], batch["hint_mask"]
    errors = []
    model.eval()
    with torch.no_grad():
        for t in (50, 300, 600):
            tt = torch.full((x0.shape[0],), t)
            a = model.schedule.alphas_cumprod[t].float()
            x_t = a.sqrt() * x0 + (1 - a).sqrt() * torch.randn(x0.shape, generator=g)
            hint = x0[..., layout.POSITIONS] * hint_mask
            pred = model(x_t, tt, text, mask, hint=hint, hint_mask=hint_mask)
            errors.append(float(hint_error(pred, hint, hint_mask, stats.std)))
    return float(np.mean(errors))


def test_a_few_stage_three_steps_reduce_the_hint_error():
    torch.manual_seed(0)
    config = ModelConfig.tiny(control_branch=True, dropout=0.0)
    model = FreeMotion(config)
    randomized(model.generation, scale=0.1)  # stands in for a trained generation module
    model.init_spatial_from_generation()
    frozen = {k: v.clone() for k, v in model.state_dict().items() if not k.split(".")[0] in ("spatial", "input_hint_block", "spatial_zero_linear")}
    stats = Stats()
    stats.mean[:] = 0.0
    batch = synthetic_batch(config)
    before = evaluate_hint_error(model, batch, stats)
    model.set_stage(3)
    optim = torch.optim.Adam(model.stage_parameters(3), lr=2e-3)
    g = torch.Generator().manual_seed(0)
    for _ in range(STEPS):
        model.train()
        loss, terms = model.training_loss(batch, 3, stats, generator=g)
        optim.zero_grad()
        loss.backward()
        optim.step()
    assert set(terms) == {"simple", "vel", "bone", "foot", "hint_m"}
    after = evaluate_hint_error(model, batch, stats)
    print(before, after)
    assert after < 0.6 * before
    state = model.state_dict()
    assert all(torch.equal(state[k], v) for k, v in frozen.items())


STEPS = 60
