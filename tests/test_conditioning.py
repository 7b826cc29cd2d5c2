"""Which earlier people a new person reads: the nearest K by closest approach over the clip."""

from __future__ import annotations

import numpy as np

from core.conditioning import nearest_people


def line(x0, z0, frames=10):
    return np.stack([np.full(frames, float(x0)), np.linspace(z0, z0 + 1.0, frames)], -1)


def test_everyone_when_the_limit_is_off_or_covers_them():
    paths = [line(0, 0), line(5, 0), line(10, 0)]
    assert nearest_people(paths, np.zeros((1, 2)), 0) == [0, 1, 2]
    assert nearest_people(paths, np.zeros((1, 2)), 3) == [0, 1, 2]


def test_the_nearest_by_closest_approach_in_generation_order():
    paths = [line(9, 0), line(1, 0), line(20, 0), line(0.5, 30)]
    anchor = np.array([[0.0, 0.0], [0.0, 30.0]])  # a path that passes person 4 at its end
    assert nearest_people(paths, anchor, 2) == [1, 3]


def test_without_an_anchor_the_most_recent_people():
    paths = [line(0, 0), line(5, 0), line(10, 0), line(15, 0)]
    assert nearest_people(paths, None, 2) == [2, 3]
