"""Implicit spatial control: the control branch, its config and checkpoints, stage 3 and generation."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from core import generate, layout, motion
from core.data.cache import Cache, Manifest
from core.data.dataset import collate
from core.data.hints import HintMotionDataset, random_hint_mask
from core.model import FreeMotion, ModelConfig, load_checkpoint, save_checkpoint
from core.model.config import LATER_FIELDS
from core.model.control import ControlSignal
from core.model.freemotion import SPATIAL_MODULES as SPATIAL
from core.model.implicit import (
    CONTROL_JOINTS,
    HINT_DIM,
    HintBlock,
    hint_error,
    hint_from_motion,
    hint_from_signal,
)
from core.scene import CheckpointMismatch, PersonSpec, SamplerSettings, SceneRequest
from core.skeleton import REST_OFFSETS
from core.text import MODEL_ID
from tests.model_inputs import B, T, inputs, randomized

# The config fields of every checkpoint written before the control branch existed.
OLD_FIELDS = {
    "input_dim", "latent_dim", "num_layers", "num_heads", "ff_size", "dropout", "text_dim", "max_len",
    "diffusion_steps", "t_bar", "cfg_scale", "text_drop", "cond_drop", "loss_weights",
}  # fmt: skip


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
            extended(x, t, text, mask, cond, cond_mask, hint, hint_mask),
            plain(x, t, text, mask, cond, cond_mask),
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
    trained = {id(p) for n in SPATIAL for p in getattr(model, n).parameters()}
    assert {id(p) for p in model.parameters() if p.requires_grad} == trained
    model.set_stage(1)
    model.train()
    assert model.generation.training and not any(p.requires_grad for p in model.spatial.parameters())
    with pytest.raises(ValueError, match="control branch"):
        FreeMotion(ModelConfig.tiny()).set_stage(3)


class Centimetres:
    """Normalised unit = 5 cm everywhere, so the geometric losses of random motions stay moderate."""

    mean = np.zeros(262, np.float32)
    std = np.full(262, 0.05, np.float32)


def placed_batch(config: ModelConfig, n: int = 8, frames: int = 12, seed: int = 0) -> dict:
    """One motion placed at n random ground offsets; the pelvis x/z path of each is its hint, the
    add-on's control. Only the hint tells the offsets apart once x_t is pure noise."""
    g = torch.Generator().manual_seed(seed)
    pattern = torch.randn(1, 1, config.input_dim, generator=g)
    motion = (pattern + 0.3 * torch.randn(1, frames, config.input_dim, generator=g)).repeat(n, 1, 1)
    offset = 2.0 * torch.randn(n, 1, 1, 2, generator=g)
    pos = motion[..., layout.POSITIONS].reshape(n, frames, 22, 3)
    pos[..., [0, 2]] += offset
    motion[..., layout.POSITIONS] = pos.reshape(n, frames, HINT_DIM)
    hint_mask = torch.zeros(n, frames, HINT_DIM, dtype=torch.bool)
    hint_mask[..., [0, 2]] = True
    return {
        "motion": motion,
        "mask": torch.ones(n, frames, dtype=torch.bool),
        "text": torch.randn(1, config.text_dim, generator=g).repeat(n, 1),
        "hint_mask": hint_mask,
    }


def high_noise_hint_error(model, batch, stats, use_hint: bool = True) -> float:
    """Hint error of x̂0 where x_t carries (almost) nothing: t = 950 and 999, fixed noise.
    ``use_hint=False`` runs the trained branch on an empty hint (what it does without the hint)."""
    g = torch.Generator().manual_seed(123)
    x0, mask, text, hint_mask = batch["motion"], batch["mask"], batch["text"], batch["hint_mask"]
    given = hint_mask if use_hint else torch.zeros_like(hint_mask)
    errors = []
    model.eval()
    with torch.no_grad():
        for t in (950, 999):
            a = model.schedule.alphas_cumprod[t].float()
            x_t = a.sqrt() * x0 + (1 - a).sqrt() * torch.randn(x0.shape, generator=g)
            tt = torch.full((x0.shape[0],), t)
            hint = hint_from_motion(x0, given)
            pred = model(x_t, tt, text, mask, hint=hint, hint_mask=given, gate_hints=False)
            errors.append(float(hint_error(pred, hint_from_motion(x0, hint_mask), hint_mask, stats.std)))
    return float(np.mean(errors))


def train(model, batch, stats, stage: int, steps: int, lr: float, seed: int = 0):
    model.set_stage(stage)
    optim = torch.optim.Adam(model.stage_parameters(stage), lr=lr)
    g = torch.Generator().manual_seed(seed)
    model.train()
    for _ in range(steps):
        loss, terms = model.training_loss(batch, stage, stats, generator=g)
        optim.zero_grad()
        loss.backward()
        optim.step()
    return terms


@pytest.mark.slow  # about 5 s on one core
def test_a_few_stage_three_steps_teach_the_branch_to_meet_the_hint():
    torch.manual_seed(0)
    config = ModelConfig.tiny(control_branch=True, dropout=0.0)
    model = FreeMotion(config)
    stats, batch = Centimetres(), placed_batch(config)
    train(model, batch, stats, stage=1, steps=80, lr=3e-3)  # a generation module that knows the motion
    model.init_spatial_from_generation()
    frozen = {k: v.clone() for k, v in model.state_dict().items() if k.split(".")[0] not in SPATIAL}
    before = high_noise_hint_error(model, batch, stats)  # = the model without a hint

    terms = train(model, batch, stats, stage=3, steps=80, lr=1e-2)
    assert set(terms) == {"simple", "vel", "bone", "foot", "contact", "hint", "hint_m"}
    after = high_noise_hint_error(model, batch, stats)
    without = high_noise_hint_error(model, batch, stats, use_hint=False)
    assert after < 0.8 * before  # the hinted prediction moved toward the hint
    assert after < 0.85 * without  # because of the hint, not of better denoising in general
    state = model.state_dict()
    assert all(torch.equal(state[k], v) for k, v in frozen.items())  # nothing else was trained


# --- stage 3 data ------------------------------------------------------------------------------


def test_random_hint_masks_follow_the_recipe():
    rng = np.random.default_rng(0)
    frames = 20
    joints, axes, counts = [], [], []
    for _ in range(1000):
        m = random_hint_mask(rng, frames)
        assert m.shape == (frames, HINT_DIM)
        per_joint = m.reshape(frames, 22, 3).any((0, 2))
        (joint,) = np.flatnonzero(per_joint)  # exactly one joint
        assert joint in CONTROL_JOINTS
        frame_any = m.any(1)
        assert (m[frame_any] == m[frame_any][0]).all()  # the same coordinates on every controlled frame
        joints.append(joint)
        axes.append(tuple(np.flatnonzero(m[frame_any][0]) - 3 * joint))
        counts.append(int(frame_any.sum()))
    joints, counts = np.array(joints), np.array(counts)
    assert 0.4 < (joints == 0).mean() < 0.6 and set(joints) == set(CONTROL_JOINTS)
    pelvis_axes = [a for a, j in zip(axes, joints) if j == 0]
    assert 0.35 < np.mean([a == (0, 2) for a in pelvis_axes]) < 0.65
    assert all(a == (0, 1, 2) for a, j in zip(axes, joints) if j != 0)
    assert counts.min() == 1 and (counts == frames).mean() > 0.2


def walk_cache(frames: int = 40) -> Cache:
    """One straight synthetic walk, as a cache with a single training clip."""
    rot = np.tile(np.eye(3), (frames + 1, 22, 1, 1))
    root = np.stack([np.zeros(frames + 1), np.full(frames + 1, 0.95), np.linspace(0, 1.5, frames + 1)], -1)
    feats = motion.features_from_positions(motion.forward_kinematics(rot, root, REST_OFFSETS))
    manifest = {"clips": [{"id": "walk", "split": "train", "start": 0, "frames": frames, "texts": ["walks"]}]}
    return Cache(feats, motion.Normalizer(feats.mean(0), feats.std(0) + 0.1), Manifest.from_json(manifest))


def test_hint_dataset_samples_and_collate():
    cache = walk_cache()
    data = HintMotionDataset(cache, "train", seed=0, place_fraction=0.5)
    samples = [data[0] for _ in range(40)]
    starts = np.array([motion.positions_from_features(s["motion"][0])[0, [0, 2]] for s in samples])
    moved = np.linalg.norm(starts, axis=-1) > 1e-6
    assert 0.2 < moved.mean() < 0.8 and np.linalg.norm(starts, axis=-1).max() <= 2.0 + 1e-6
    for s in samples:
        assert s["hint_mask"].shape == (len(s["motion"]), HINT_DIM) and s["hint_mask"].any()
    data.max_frames = 25
    short = [data[0], data[0]]
    batch = collate([samples[0], short[0]], cache.normalizer)
    assert batch["hint_mask"].shape == (2, 40, HINT_DIM) and batch["hint_mask"].dtype == torch.bool
    assert not batch["hint_mask"][1, 25:].any() and torch.equal(
        batch["hint_mask"][1, :25], torch.from_numpy(short[0]["hint_mask"])
    )


# --- generation --------------------------------------------------------------------------------


def test_hint_from_a_pelvis_path_leaves_the_height_free():
    frames = 6
    targets = torch.tensor([[1.0, 2.0]] * frames)
    frame_mask = torch.tensor([True, False, True, True, False, True])
    mean, std = np.arange(262, dtype=np.float32) * 0.01, np.full(262, 0.5, np.float32)
    hint, mask = hint_from_signal(ControlSignal(targets, frame_mask), mean, std)
    assert hint.shape == mask.shape == (frames, HINT_DIM)
    assert torch.equal(mask.any(1), frame_mask) and set(torch.nonzero(mask)[:, 1].tolist()) == {0, 2}
    assert torch.allclose(hint[0, [0, 2]], torch.tensor([(1.0 - 0.0) / 0.5, (2.0 - 0.02) / 0.5]))
    assert hint[~mask].abs().sum() == 0
    # In metres the hint reads back as the path.
    pred = torch.zeros(frames, 262)
    pred[:, :HINT_DIM] = hint
    assert float(hint_error(pred, hint, mask, std)) == 0.0


def _checkpoint(tmp_path, name: str, branch: bool):
    torch.manual_seed(0)
    model = FreeMotion(ModelConfig.tiny(text_dim=384, control_branch=branch))
    with torch.no_grad():  # zero-initialised layers get weight, so the branch acts on the output
        for p in model.parameters():
            if p.abs().sum() == 0:
                p.normal_(0, 0.02)
    norm = motion.Normalizer(np.zeros(262, np.float32), np.ones(262, np.float32))
    path = tmp_path / name
    save_checkpoint(path, model, norm, MODEL_ID, {"stage": 3 if branch else 2})
    return path.with_suffix(".safetensors")


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    folder = tmp_path_factory.mktemp("ckpt")
    return _checkpoint(folder, "branch", True), _checkpoint(folder, "plain", False)


def scene(path_for=None, frames=30, **settings):
    people = [PersonSpec(f"a person walks {k}", frames) for k in range(2)]
    if path_for is not None:
        people[path_for].path = np.stack([np.linspace(0, 2, frames), np.linspace(1, 0, frames)], -1)
    return SceneRequest(people, "", SamplerSettings(steps=4, **settings))


def test_implicit_control_steers_only_its_person(checkpoints):
    branch, _ = checkpoints
    implicit = {"explicit_control": False, "implicit_control": True}
    free = generate.generate_scene(scene(None, **implicit), branch)
    second = generate.generate_scene(scene(1, **implicit), branch)
    assert np.array_equal(free[0].positions, second[0].positions)  # person 1 untouched
    assert not np.allclose(free[1].positions, second[1].positions, atol=1e-4)  # person 2 steered
    first = generate.generate_scene(scene(0, **implicit), branch)
    assert not np.allclose(free[0].positions, first[0].positions, atol=1e-4)
    # Switched off, the branch is not used at all.
    off = generate.generate_scene(scene(1, explicit_control=False, implicit_control=False), branch)
    assert all(np.array_equal(a.positions, b.positions) for a, b in zip(free, off, strict=True))


def test_implicit_control_without_a_branch_is_ignored(checkpoints):
    _, plain = checkpoints
    free = generate.generate_scene(scene(None, explicit_control=False), plain)
    asked = generate.generate_scene(scene(1, explicit_control=False, implicit_control=True), plain)
    assert all(np.array_equal(a.positions, b.positions) for a, b in zip(free, asked, strict=True))


def test_explicit_and_implicit_control_together(checkpoints):
    branch, _ = checkpoints
    req = scene(1, explicit_control=True, implicit_control=True)
    out = generate.generate_scene(req, branch)
    err = np.linalg.norm(out[1].positions[:, 0, [0, 2]] - req.people[1].path, axis=-1).mean()
    assert err < 0.05
    assert np.array_equal(out[0].positions, generate.generate_scene(scene(None), branch)[0].positions)


def test_spacing_pushes_only_where_people_are_too_close():
    from core.model.control import Spacing, pelvis_ground, spacing_step

    T = 6
    mean, std = torch.zeros(262), torch.ones(262)
    x0 = torch.zeros(T, 262)  # every joint at the origin, on every frame
    other = np.zeros((T, 262))
    other[:, 0] = [0.0, 0.1, 0.3, 2.0, 5.0, 0.0]  # the other pelvis's x per frame
    spacing = Spacing.from_features([other], T, distance=1.0)
    free = torch.tensor([True] * 5 + [False])  # the last frame is held (say, by a path)
    out = x0
    for _ in range(60):
        out = spacing_step(out, spacing, mean, std, 0.25, free)
    gap = (pelvis_ground(out, mean, std) - spacing.others[0]).norm(dim=-1)
    assert (gap[:3] > 1.0 - 1e-4).all()  # pushed out to the distance, even from the same spot
    assert torch.equal(out[3:], x0[3:])  # far enough already, or not free: untouched
    assert Spacing.from_features([other], T, distance=0.0) is None
    assert Spacing.from_features([], T, distance=1.0) is None


def test_reach_pulls_toward_the_nearest_person_only_where_everyone_is_out_of_reach():
    from core.model.control import Spacing, pelvis_ground, spacing_step

    T = 5
    mean, std = torch.zeros(262), torch.ones(262)
    x0 = torch.zeros(T, 262)  # the person's pelvis at the origin on every frame
    near, far = np.zeros((T, 262)), np.zeros((T, 262))
    near[:, 0] = [1.0, 3.0, 3.0, 0.7, 3.0]  # x of one other pelvis
    far[:, 2] = [4.0, -4.0, 2.5, 4.0, 4.0]  # z of another
    spacing = Spacing.from_features([near, far], T, distance=0.5, reach=1.5)
    free = torch.tensor([True] * 4 + [False])
    out = x0
    for _ in range(80):
        out = spacing_step(out, spacing, mean, std, 0.25, free)
    p = pelvis_ground(out, mean, std)
    gap = (p[None] - spacing.others).norm(dim=-1).min(0).values
    # Within reach and apart already, or held: not moved (frame 0's step to frame 1 changes).
    assert torch.equal(out[[0, 3, 4], :66], x0[[0, 3, 4], :66]) and torch.equal(out[3:], x0[3:])
    assert (gap[1:3] < 1.5 + 1e-3).all() and (gap[1:3] > 1.5 - 0.05).all()  # pulled just into reach
    assert p[1, 0] > 1.0 and abs(p[1, 1]) < 1e-4  # frame 1: toward the nearer person (x), not z
    assert p[2, 1] > 0.9 and abs(p[2, 0]) < 1e-4  # frame 2: the other one is nearer
    assert Spacing.from_features([near], T, distance=0.0, reach=1.5) is None  # placed freely: no pull


def test_people_who_are_together_are_told_by_their_words():
    from core import partners

    for text in (
        "two people dance salsa together",
        "a person dances salsa with their partner",
        "they walk hand in hand",
        "two friends hug",
        "a couple holding hands",
    ):
        assert partners.reach(text) >= 0.8, text
    for text in (
        "a person walks forward",
        "two people fight",
        "a person walks over to them",
        "a person claps their hands together",
        "someone jumps with both feet together",
        "a person dances salsa without a partner",
    ):
        assert partners.reach(text) == 0.0, text


def test_sparse_way_points_bend_the_path_instead_of_pulling_single_frames():
    from core.model.control import ControlSignal, pelvis_ground, spread, translation_step

    T = 10
    mean, std = torch.zeros(262), torch.ones(262)
    mask = torch.zeros(T, dtype=torch.bool)
    mask[[2, 6]] = True
    targets = torch.zeros(T, 2)
    targets[2], targets[6] = torch.tensor([1.0, 0.0]), torch.tensor([2.0, -1.0])
    signal = ControlSignal(targets, mask)
    out = torch.zeros(T, 262)
    for _ in range(60):
        out = translation_step(out, signal, mean, std, 0.25, spread(mask))
    x, z = pelvis_ground(out, mean, std).T
    expected_x = torch.tensor([1.0, 1.0, 1.0, 1.25, 1.5, 1.75, 2.0, 2.0, 2.0, 2.0])
    assert torch.allclose(x, expected_x, atol=1e-4) and torch.allclose(z, -(expected_x - 1), atol=1e-4)
    assert torch.equal(spread(torch.ones(4, dtype=torch.bool)), torch.eye(4))  # a full path: frame by frame
