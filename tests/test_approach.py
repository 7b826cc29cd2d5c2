"""A person whose prompt says they walk over to someone arrives in front of them (core.approach)."""

from __future__ import annotations

import numpy as np
import pytest
from addon_motions import walk

from core import approach, integrity, motion


@pytest.mark.parametrize(
    "text",
    [
        "a person walks over to them",
        "someone walks up to the other person",
        "a person approaches them",
        "a man runs towards her",
        "a woman hurries over to the group",
        "a person walks toward the other person",
    ],
)
def test_prompts_that_go_up_to_someone(text):
    assert approach.approaches(text)


@pytest.mark.parametrize(
    "text",
    [
        "a person walks forward",
        "a person walks to the left",
        "two people walk side by side",
        "a person waves to them",
        "a person turns to them and bows",
    ],
)
def test_prompts_that_do_not(text):
    assert not approach.approaches(text)


def _features(positions: np.ndarray) -> np.ndarray:
    return motion.features_from_positions(np.concatenate([positions, positions[-1:]])).astype(np.float64)


def test_a_walker_ends_a_metre_in_front_of_the_person_it_walks_to_and_stays_whole():
    stander = walk(120, speed=0.0, turn=0.0).positions + [3.0, 0.0, -1.0]
    walker = walk(120, speed=1.2, turn=0.2, seed=1).positions  # walking away from the stander
    out = approach.arrive(_features(walker), _features(stander))
    p = out[:, :66].reshape(len(out), 22, 3)
    front = motion.facing(stander[-1])
    np.testing.assert_allclose(
        p[-1, 0, [0, 2]], stander[-1, 0, [0, 2]] + approach.DISTANCE * front[[0, 2]], atol=1e-9
    )
    # Arriving towards the stander's front: the walker faces the stander.
    assert motion.facing(p[-1]) @ front < -0.9
    # Rigid: the same bones, speeds and facing against travel.
    np.testing.assert_allclose(integrity.bone_lengths(p), integrity.bone_lengths(walker), atol=1e-5)
    assert integrity.max_joint_speed(p) == pytest.approx(integrity.max_joint_speed(walker), abs=1e-4)
    assert integrity.facing_error(p) == pytest.approx(integrity.facing_error(walker), abs=0.01)
    assert integrity.pelvis_distance(p, stander)[0] > 3.0  # it came from afar


def test_someone_who_does_not_travel_is_left_where_the_model_put_them():
    stander = _features(walk(90, speed=0.0).positions)
    still = _features(walk(90, speed=0.0, seed=2).positions + [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(approach.arrive(still, stander), still)
