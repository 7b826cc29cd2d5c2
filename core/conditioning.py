"""Which earlier people a new person is conditioned on: the nearest few, not everyone.

The interaction module attends to every condition person, so conditioning person k on all k-1
earlier people makes a crowd cost grow with its size. People far away barely shape a person's
motion; the nearest K do (bounded conditioning). Everyone still takes part in personal space.
"""

from __future__ import annotations

import numpy as np

from . import layout


def pelvis_ground(features: np.ndarray) -> np.ndarray:
    """[T, 2] pelvis (x, z) of denormalised features [T, 262]."""
    return np.asarray(features[:, layout.POSITIONS]).reshape(len(features), 22, 3)[:, 0, [0, 2]]


def nearest_people(earlier: list[np.ndarray], anchor: np.ndarray | None, limit: int) -> list[int]:
    """Indices (in generation order) of the ``limit`` earlier people nearest to ``anchor``.

    ``earlier`` holds each earlier person's pelvis ground path [T_j, 2]; ``anchor`` is where the
    new person will be, [A, 2] (its controlled path points, or its start placement), or None when
    nothing says where it goes: then the most recently generated people are taken, those the
    sampler has just placed around it. A person's distance is its closest approach to the anchor
    over the clip. ``limit`` 0 (or at least ``len(earlier)``) keeps everyone.
    """
    n = len(earlier)
    if limit <= 0 or limit >= n:
        return list(range(n))
    if anchor is None or len(anchor) == 0:
        return list(range(n - limit, n))
    anchor = np.asarray(anchor, dtype=np.float64)
    closest = [
        float(np.linalg.norm(path[:, None, :] - anchor[None, :, :], axis=-1).min()) for path in earlier
    ]
    chosen = np.argsort(closest, kind="stable")[:limit]
    return sorted(int(i) for i in chosen)
