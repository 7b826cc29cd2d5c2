"""core.terrain: a step up the ground is taken over a few frames, and bad heights are refused."""

from __future__ import annotations

import numpy as np
import pytest

from core import terrain


def test_a_step_up_is_climbed_smoothly_and_flat_ground_is_kept():
    heights = np.r_[np.zeros(30), np.full(30, 0.4)]
    lift = terrain.ground_lift(heights)
    np.testing.assert_allclose(lift[:15], 0.0, atol=1e-9)
    np.testing.assert_allclose(lift[-15:], 0.4, atol=1e-9)
    assert np.abs(np.diff(lift)).max() < 0.1  # no 40 cm jump in one frame
    np.testing.assert_allclose(terrain.ground_lift(np.full(20, 2.0)), 2.0, atol=1e-12)


def test_heights_that_are_not_one_finite_number_a_frame_are_refused():
    with pytest.raises(ValueError, match="finite"):
        terrain.ground_lift(np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match="one finite number a frame"):
        terrain.ground_lift(np.zeros((4, 2)))
