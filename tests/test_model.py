"""The FreeMotion network: shapes, masks, the interaction wiring, training stages and checkpoints."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from core.model import FreeMotion, ModelConfig, load_checkpoint, save_checkpoint
from core.model.denoiser import Denoiser
from core.scene import CheckpointMismatch, InvalidInput
from tests.model_inputs import B, T, inputs, randomized


@pytest.fixture
def config():
    return ModelConfig.tiny()


def test_paper_size_matches_the_reference_parameter_count():
    with torch.device("meta"):
        model = FreeMotion(ModelConfig.paper(text_dim=768))
    count = sum(p.numel() for p in model.generation.parameters())
    assert count == 154_558_726  # reference §6.2, with CLIP's 768-d text
    assert len(model.zero_linear) == 8


@pytest.mark.parametrize("P", [0, 1, 2, 3])
def test_shapes_and_padding_with_any_number_of_people(config, P):
    model = randomized(FreeMotion(config))
    x, t, text, mask, cond, cond_mask = inputs(config, P)
    out = model(x, t, text, mask, cond, cond_mask)
    assert out.shape == (B, T, config.input_dim)
    assert torch.isfinite(out).all()

    # Padded frames of the target and of the condition people are never attended to.
    x2, cond2 = x.clone(), cond.clone()
    x2[1, 9:] += 5.0
    cond2[1, :, 9:] -= 5.0
    out2 = model(x2, t, text, mask, cond2, cond_mask)
    assert torch.allclose(out[:, :9], out2[:, :9], atol=1e-5)
    assert torch.equal(out[0], out2[0])


def test_interaction_features_per_block(config):
    denoiser = randomized(Denoiser(config, output=False))
    x, t, text, mask, cond, cond_mask = inputs(config, 2)
    features = denoiser(x, t, text, mask, cond, cond_mask, return_features=True)
    assert len(features) == config.num_layers
    assert all(f.shape == (B, T, config.latent_dim) for f in features)
    assert denoiser.out is None


def test_condition_people_change_the_output(config):
    model = randomized(FreeMotion(config))
    x, t, text, mask, cond, cond_mask = inputs(config, 1)
    alone = model(x, t, text, mask)
    assert not torch.allclose(alone, model(x, t, text, mask, cond, cond_mask))
    assert torch.equal(alone, model(x, t, text, mask, cond[:, :0], cond_mask[:, :0]))


def test_injections_are_zero_until_trained_even_after_the_copy(config):
    model = FreeMotion(config)
    randomized(model.generation)
    x, t, text, mask, cond, cond_mask = inputs(config, 2)
    alone = model.generation(x, t, text, mask)
    assert alone.abs().sum() > 0
    assert torch.equal(model(x, t, text, mask, cond, cond_mask), alone)

    randomized(model.zero_linear)
    model.init_interaction_from_generation()
    generation = model.generation.state_dict()
    for k, v in model.interaction.state_dict().items():
        assert torch.equal(v, generation[k]), k
    assert torch.equal(model(x, t, text, mask, cond, cond_mask), alone)


def test_a_fully_masked_person_carries_no_information(config):
    model = randomized(FreeMotion(config))
    x, t, text, mask, cond, cond_mask = inputs(config, 2)
    hidden = cond_mask.clone()
    hidden[:, 1] = False
    out = model(x, t, text, mask, cond, hidden)
    assert torch.isfinite(out).all()
    assert torch.allclose(out, model(x, t, text, mask, cond[:, :1], cond_mask[:, :1]), atol=1e-5)
    other = cond.clone()
    other[:, 1] = 100.0
    assert torch.allclose(out, model(x, t, text, mask, other, hidden), atol=1e-5)

    # Nobody visible: the interaction module sees what it sees without condition people.
    nobody = torch.zeros_like(cond_mask)
    features = model.interaction(x, t, text, mask, cond, nobody, return_features=True)
    without = model.interaction(x, t, text, mask, return_features=True)
    assert all(torch.allclose(a, b, atol=1e-5) for a, b in zip(features, without))
    assert all(torch.isfinite(f).all() for f in features)


def test_fully_padded_target_stays_finite(config):
    model = randomized(FreeMotion(config))
    x, t, text, mask, cond, cond_mask = inputs(config, 1)
    mask[0] = False
    assert torch.isfinite(model(x, t, text, mask, cond, cond_mask)).all()


def test_text_vector_is_the_sum():
    a, b = torch.randn(3, 16), torch.randn(3, 16)
    assert torch.equal(FreeMotion.text_vector(a, b), a + b)
    assert FreeMotion.text_vector(a) is a


def test_stage_two_trains_only_the_interaction_module(config):
    model = FreeMotion(config)
    randomized(model.generation)
    model.init_interaction_from_generation()
    model.set_stage(2)
    model.train()
    assert not model.generation.training and model.interaction.training
    assert all(not p.requires_grad for p in model.generation.parameters())
    x, t, text, mask, cond, cond_mask = inputs(config, 1)
    batch = {"motion": x, "mask": mask, "text": text, "cond": cond, "cond_mask": cond_mask}
    stats = type("Stats", (), {"mean": np.zeros(262, np.float32), "std": np.ones(262, np.float32)})
    loss, _ = model.training_loss(batch, 2, stats, generator=torch.Generator().manual_seed(0))
    loss.backward()
    assert all(p.grad is None for p in model.generation.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.zero_linear.parameters())
    trained = [*model.interaction.parameters(), *model.zero_linear.parameters()]
    assert {id(p) for p in model.stage_parameters(2)} == {id(p) for p in trained}

    model.set_stage(1)
    model.train()
    assert model.generation.training
    assert all(p.requires_grad for p in model.generation.parameters())
    assert all(not p.requires_grad for p in model.interaction.parameters())


def test_config_round_trip_and_strictness():
    config = ModelConfig.small(loss_weights={"vel": 1.0})
    again = ModelConfig.from_dict(json.loads(json.dumps(config.to_dict())))
    assert again == config and again.loss_weights["bone"] == 10.0
    with pytest.raises(ValueError, match="unknown"):
        ModelConfig.from_dict({**config.to_dict(), "spatial": True})
    with pytest.raises(ValueError, match="missing"):
        ModelConfig.from_dict({k: v for k, v in config.to_dict().items() if k != "ff_size"})
    with pytest.raises(ValueError):
        ModelConfig(latent_dim=30, num_heads=4)


# --- checkpoints ---------------------------------------------------------------------------


class Stats:
    def __init__(self, dim=262):
        rng = np.random.default_rng(0)
        self.mean = rng.normal(size=dim).astype(np.float32)
        self.std = rng.uniform(0.1, 1.0, size=dim).astype(np.float32)


def saved(tmp_path, config, half=False):
    model = randomized(FreeMotion(config))
    save_checkpoint(tmp_path / "ckpt", model, Stats(), "minilm-test", {"steps": 12, "data": ["x"]}, half=half)
    return model


def test_checkpoint_round_trip_gives_identical_outputs(tmp_path, config):
    model = saved(tmp_path, config)
    assert {p.name for p in tmp_path.iterdir()} == {"ckpt.safetensors", "ckpt.json"}
    ck = load_checkpoint(tmp_path / "ckpt.safetensors", expected=config)
    assert ck.config == config and not ck.model.training
    assert ck.text_encoder == "minilm-test" and ck.metadata == {"steps": 12, "data": ["x"]}
    assert np.array_equal(ck.mean, Stats().mean) and np.array_equal(ck.std, Stats().std)
    args = inputs(config, 2)
    with torch.no_grad():
        assert torch.equal(ck.model(*args), model(*args))


def test_half_precision_checkpoint_loads_as_float32(tmp_path, config):
    model = saved(tmp_path, config, half=True)
    stored = load_file(tmp_path / "ckpt.safetensors")
    assert stored["normalizer.std"].dtype == torch.float32
    assert all(v.dtype == torch.float16 for k, v in stored.items() if not k.startswith("normalizer."))
    ck = load_checkpoint(tmp_path / "ckpt")
    assert all(p.dtype == torch.float32 for p in ck.model.parameters())
    assert np.array_equal(ck.std, Stats().std)
    original = model.state_dict()
    assert all(torch.equal(v, original[k].half().float()) for k, v in ck.model.state_dict().items())
    args = inputs(config, 1)
    with torch.no_grad():
        assert torch.allclose(ck.model(*args), model(*args), atol=0.05)


def test_checkpoint_of_another_architecture_is_refused(tmp_path, config):
    saved(tmp_path, config)
    with pytest.raises(CheckpointMismatch, match="latent_dim 32 \\(expected 64\\)"):
        load_checkpoint(tmp_path / "ckpt", expected=ModelConfig.tiny(latent_dim=64))

    header_path = tmp_path / "ckpt.json"
    header = json.loads(header_path.read_text())
    header["config"]["ff_size"] = 128  # the JSON now describes another model than the weights
    header_path.write_text(json.dumps(header))
    with pytest.raises(CheckpointMismatch, match="wrong shape .*linear1"):
        load_checkpoint(tmp_path / "ckpt")

    header["config"]["ff_size"] = config.ff_size
    header["config"]["spatial_branch"] = True
    header_path.write_text(json.dumps(header))
    with pytest.raises(CheckpointMismatch, match="spatial_branch"):
        load_checkpoint(tmp_path / "ckpt")

    header_path.write_text(json.dumps({"something": "else"}))
    with pytest.raises(CheckpointMismatch, match="not a freemotion"):
        load_checkpoint(tmp_path / "ckpt")


def test_checkpoint_with_missing_or_extra_tensors_is_refused(tmp_path, config):
    saved(tmp_path, config)
    weights = tmp_path / "ckpt.safetensors"
    tensors = load_file(weights)
    extra = {**tensors, "spatial_control_branch.w": torch.zeros(2)}
    save_file(extra, weights)
    with pytest.raises(CheckpointMismatch, match="unexpected spatial_control_branch.w"):
        load_checkpoint(weights)
    save_file({k: v for k, v in tensors.items() if not k.startswith("zero_linear.1.")}, weights)
    with pytest.raises(CheckpointMismatch, match="missing zero_linear.1.bias, zero_linear.1.weight"):
        load_checkpoint(weights)
    save_file({k: v for k, v in tensors.items() if k != "normalizer.std"}, weights)
    with pytest.raises(CheckpointMismatch, match="normalizer.std"):
        load_checkpoint(weights)
    weights.write_bytes(b"not a safetensors file")
    with pytest.raises(CheckpointMismatch, match="cannot read"):
        load_checkpoint(weights)
    with pytest.raises(InvalidInput, match="not found"):
        load_checkpoint(tmp_path / "nothing.safetensors")


@pytest.mark.parametrize("queries", [None, 4])
def test_attention_equals_torch_multihead_attention_with_a_zero_key(queries):
    from core.model.blocks import MultiHeadAttention

    torch.manual_seed(0)
    reference = torch.nn.MultiheadAttention(16, 4, batch_first=True, add_zero_attn=True).eval()
    own = MultiHeadAttention(16, 4, dropout=0.1).eval()
    own.load_state_dict(reference.state_dict())  # the same parameters under the same names
    x = torch.randn(3, 10, 16)
    pad = torch.zeros(3, 10, dtype=torch.bool)
    pad[1, 6:] = True
    pad[2] = True  # every key masked: only the zero key is left
    for mask in (pad, torch.zeros_like(pad), None):
        expected = reference(x, x, x, key_padding_mask=mask, need_weights=False)[0]
        got = own(x, mask, queries)
        assert torch.allclose(got, expected[:, :queries], atol=1e-6)


def test_attention_logits_are_those_torch_multihead_attention_weighs_by():
    from core.model.blocks import MultiHeadAttention

    torch.manual_seed(0)
    reference = torch.nn.MultiheadAttention(16, 4, batch_first=True, add_zero_attn=True).eval()
    own = MultiHeadAttention(16, 4, dropout=0.0).eval()
    own.load_state_dict(reference.state_dict())
    x = torch.randn(2, 7, 16)
    weights = reference(x, x, x, need_weights=True, average_attn_weights=False)[1]  # [B, H, N, N + 1]
    logits = own.logits(x)
    with_zero_key = torch.cat([logits, logits.new_zeros(2, 4, 7, 1)], dim=-1)
    assert torch.allclose(with_zero_key.softmax(-1), weights, atol=1e-6)


def test_the_last_interaction_block_skips_only_unused_work(config):
    """The features of the shortcut (target rows only in the last block) equal the full blocks'."""
    denoiser = randomized(Denoiser(config, output=False))
    x, t, text, mask, cond, cond_mask = inputs(config, 2)
    fast = denoiser(x, t, text, mask, cond, cond_mask, return_features=True)
    full = []
    original = [block.forward for block in denoiser.blocks]
    for block, forward in zip(denoiser.blocks, original, strict=True):
        block.forward = lambda *a, forward=forward, **k: forward(*a, **{**k, "target_only": False})
    try:
        with torch.no_grad():
            full = denoiser(x, t, text, mask, cond, cond_mask, return_features=True)
    finally:
        for block in denoiser.blocks:
            del block.forward
    assert all(torch.allclose(a, b, atol=1e-5) for a, b in zip(fast, full, strict=True))


def test_bfloat16_model_stays_close_to_float32(config):
    model = randomized(FreeMotion(config))
    x, t, text, mask, cond, cond_mask = inputs(config, 2)
    expected = model(x, t, text, mask, cond, cond_mask)
    half = copy.deepcopy(model).to(torch.bfloat16)
    got = half(x.bfloat16(), t, text.bfloat16(), mask, cond.bfloat16(), cond_mask).float()
    assert ((got - expected).norm() / expected.norm()) < 0.05


def test_precision_names(monkeypatch):
    from core.model import precision

    assert precision.resolve("float32") is torch.float32
    assert precision.resolve("bfloat16") is torch.bfloat16
    monkeypatch.setattr(precision, "native_bfloat16", lambda device="cpu": False)
    assert precision.resolve("auto") is torch.float32
    monkeypatch.setattr(precision, "native_bfloat16", lambda device="cpu": True)
    assert precision.resolve("auto") is torch.bfloat16
    with pytest.raises(ValueError, match="precision must be one of"):
        precision.resolve("float16")


@pytest.mark.parametrize("k", [2, 5])
@pytest.mark.parametrize("P", [0, 2])
def test_several_frames_a_token_keep_every_frame_and_ignore_padding(k, P):
    """T = 12 frames in tokens of k (5 leaves a partly padded last token); the second sample's
    padding from frame 9 shares a token with valid frames and still must not count."""
    config = ModelConfig.tiny(frames_per_token=k)
    model = randomized(FreeMotion(config))
    x, t, text, mask, cond, cond_mask = inputs(config, P)
    out = model(x, t, text, mask, cond, cond_mask)
    assert out.shape == (B, T, config.input_dim)
    assert model.generation.motion_embed.in_features == k * config.input_dim
    x2, cond2 = x.clone(), cond.clone()
    x2[1, 9:] += 5.0
    cond2[1, :, 9:] -= 5.0
    out2 = model(x2, t, text, mask, cond2, cond_mask)
    assert torch.allclose(out[1, :9], out2[1, :9], atol=1e-5)
    assert torch.equal(out[0], out2[0])
    # Every frame of a token has its own output: the frames of one token are not copies.
    assert not torch.allclose(out[0, 0], out[0, 1])
    if P:
        assert not torch.allclose(out, model(x, t, text, mask))  # the conditions are read


def test_frames_per_token_is_part_of_the_architecture(tmp_path):
    config = ModelConfig.tiny(frames_per_token=2)
    assert ModelConfig.from_dict(config.to_dict()) == config
    assert "frames_per_token" not in ModelConfig.tiny().to_dict()  # older readers see no new field
    saved(tmp_path, config)
    assert load_checkpoint(tmp_path / "ckpt").model.config.frames_per_token == 2
    with pytest.raises(CheckpointMismatch, match="frames_per_token 2 \\(expected 1\\)"):
        load_checkpoint(tmp_path / "ckpt", expected=ModelConfig.tiny())
    with pytest.raises(ValueError, match="frames_per_token"):
        ModelConfig.tiny(frames_per_token=0)


def test_bfloat16_training_attention_equals_the_fused_kernel():
    """The explicit softmax path taken for bfloat16 training gives torch's fused result and
    gradients, masks and the zero key included."""
    from core.model.blocks import MultiHeadAttention

    torch.manual_seed(0)
    attention = MultiHeadAttention(32, 4, dropout=0.0).bfloat16()
    x = torch.randn(3, 10, 32, dtype=torch.bfloat16, requires_grad=True)
    pad = torch.zeros(3, 10, dtype=torch.bool)
    pad[1, 6:] = True
    pad[2] = True
    explicit = attention(x, pad)  # grad enabled, bfloat16, CPU: the explicit path
    explicit.float().square().sum().backward()
    grad = x.grad.clone()
    x.grad = None
    with torch.no_grad():
        fused = attention(x.detach(), pad)
    assert torch.allclose(explicit.detach().float(), fused.float(), atol=2e-2)
    reference = attention.float()
    x32 = x.detach().float().requires_grad_()
    reference(x32, pad).square().sum().backward()
    assert ((grad.float() - x32.grad).norm() / x32.grad.norm()) < 0.05


def test_attention_weights_are_dropped_only_on_the_benchs_earlier_path():
    """Training in float32 (a CPU without bfloat16, a GPU) trains the same model as the bfloat16
    path, which never drops attention weights; only the training bench's emulation of the earlier
    code path (``explicit_training`` off) does."""
    from core.model.blocks import MultiHeadAttention

    torch.manual_seed(0)
    attention = MultiHeadAttention(16, 2, dropout=0.5).train()
    x = torch.randn(2, 5, 16)
    assert torch.equal(attention(x), attention(x))
    attention.explicit_training = False
    assert not torch.equal(attention(x), attention(x))
