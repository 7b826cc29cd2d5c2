"""End to end with the committed default checkpoint: a few DDIM steps on short clips."""

from __future__ import annotations

import numpy as np
import pytest

from core import motion
from core.generate import default_checkpoint, get_generator
from core.scene import PersonSpec, SamplerSettings, SceneRequest
from core.tools import body_check

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def generator():
    if not default_checkpoint().exists():
        pytest.fail(f"the embedded default checkpoint {default_checkpoint()} is missing")
    return get_generator()


def scene(*texts, frames=60, steps=8, **settings):
    people = [PersonSpec(t, frames) for t in texts]
    return SceneRequest(people, "two people meet", SamplerSettings(steps=steps, seed=1, **settings))


def test_default_model_generates_people_that_stand_on_the_floor(generator):
    out = generator.generate(scene("a person waves with the right hand", "a person walks up to them"))
    assert len(out) == 2
    for p in out:
        assert p.positions.shape == (60, 22, 3) and np.isfinite(p.positions).all()
        fk = motion.forward_kinematics(p.rotations, p.root_translation, p.offsets)
        assert np.abs(fk - p.positions).max() < 1e-9
        height = p.positions[:, 15, 1].mean() - p.positions[..., 1].min(axis=1).mean()
        assert 1.0 < height < 2.0  # a standing human, head above feet
        assert np.isin(np.round(p.contacts), [0, 1]).all()


def test_explicit_guidance_lowers_the_pelvis_error_on_the_default_model(generator):
    frames = 90
    path = np.stack([np.linspace(0, 1.5, frames), np.linspace(0, 2.5, frames)], -1)
    req = scene("a person walks forward", frames=frames, implicit_control=False)
    free = generator.generate(req)[0]
    req.people[0].path = path
    steered = generator.generate(req)[0]

    def err(p):
        return np.linalg.norm(p.positions[:, 0, [0, 2]] - path, axis=-1).mean()

    assert err(steered) < err(free)
    assert err(steered) < 0.05


def test_controls_for_person_two_do_not_move_person_one(generator):
    req = scene("a person waves", "a person walks to them")
    a = generator.generate(req)
    req.people[1].path = np.tile([[1.0, 1.0]], (60, 1))
    b = generator.generate(req)
    assert np.array_equal(a[0].positions, b[0].positions)
    assert not np.allclose(a[1].positions, b[1].positions)


@pytest.mark.parametrize("side", ["left", "right"])
def test_the_named_hand_is_the_one_that_waves(generator, side):
    from core.skeleton import JOINT_INDEX

    (p,) = generator.generate(scene(f"a person waves with the {side} hand", frames=90, steps=15))
    up = {
        s: (
            p.positions[:, JOINT_INDEX[f"{s}_wrist"], 1] > p.positions[:, JOINT_INDEX[f"{s}_shoulder"], 1]
        ).mean()
        for s in ("left", "right")
    }
    other = "left" if side == "right" else "right"
    assert up[side] > 0.3 and up[side] > up[other]


@pytest.mark.parametrize("name", list(body_check.PATHS))
def test_a_drawn_path_keeps_the_walker_whole(generator, name):
    """On the pelvis path, legs as long as without the path, on the floor, facing along the path,
    never faster than a person (core.tools.body_check's bounds, product defaults)."""
    frames, path = body_check.PATHS[name]
    r = body_check.path_case(generator, SamplerSettings(seed=0), frames, path)
    assert all(r["checks"].values()), r


def test_personal_space_moves_people_without_teleporting_them(generator):
    r = body_check.scene_case(generator, SamplerSettings(seed=0), "circle of 4")
    assert r["checks"]["speed"] and r["checks"]["floor"], r  # the fastest joint: see docs/BODY.md
    for person in r["people"]:
        assert person["largest_pelvis_step"] < 0.3


def test_the_first_person_starts_exactly_at_its_placement(generator):
    r = body_check.scene_case(generator, SamplerSettings(seed=0), "start at")
    assert all(r["checks"].values()), r
