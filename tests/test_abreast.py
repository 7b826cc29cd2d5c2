"""Walkers told to go side by side walk the first one's path beside it (core.abreast)."""

from __future__ import annotations

import numpy as np
import pytest
from addon_motions import walk

from core import abreast, motion
from core.conditioning import pelvis_ground


@pytest.mark.parametrize(
    "text",
    [
        "three people walk side by side",
        "two friends march abreast",
        "they jog alongside each other",
        "people walk shoulder-to-shoulder",
        "two people walk side-by-side",
    ],
)
def test_texts_that_say_side_by_side(text):
    assert abreast.side_by_side(text)


@pytest.mark.parametrize(
    "text", ["a person walks forward", "two people walk one behind the other", "a person sidesteps"]
)
def test_texts_that_do_not(text):
    assert not abreast.side_by_side(text)


def test_followers_fill_places_left_right_then_further_out():
    assert [abreast.place(i) for i in range(1, 6)] == [1, -1, 2, -2, 3]
    with pytest.raises(ValueError):
        abreast.place(0)


def _features(positions: np.ndarray) -> np.ndarray:
    return motion.features_from_positions(np.concatenate([positions, positions[-1:]])).astype(np.float64)


def test_a_follower_walks_the_leaders_path_a_spacing_to_its_side_through_a_turn():
    leader = _features(walk(150, speed=1.2, turn=0.4).positions)
    path = pelvis_ground(leader)
    first, second = abreast.beside(leader, 1, 180), abreast.beside(leader, 2, 180)
    # Beside the leader at every frame, on its left (+X when facing +Z) then on its right.
    for follower, side in ((first, 1.0), (second, -1.0)):
        np.testing.assert_allclose(np.linalg.norm(follower[:150] - path, axis=1), abreast.SPACING, atol=1e-9)
        facing = motion.facing(motion.positions_from_features(leader))[:, [0, 2]]
        left = np.stack([facing[:, 1], -facing[:, 0]], -1)
        assert (np.einsum("fi,fi->f", follower[:150] - path, left) * side > 0.9 * abreast.SPACING).all()
    # The turn is followed: the follower's own travel turns with the leader's.
    assert np.linalg.norm(first[149] - first[0]) > 3.0
    # Frames past the leader's end are left free, not invented.
    assert np.isnan(first[150:]).all()


def test_a_leader_who_stands_leads_no_one():
    assert abreast.beside(_features(walk(90, speed=0.0).positions), 1, 90) is None
