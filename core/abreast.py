"""People who walk side by side keep abreast of the first of them.

The interaction module places a later walker beside the first one, but at its own speed: the
synthetic side-by-side pairs it learnt from join two real walks of unrelated speeds, so three
people told to walk side by side spread out along the way (travels of 3.3 against 5.4 m in 4 s).
A scene whose text says so gives each later walker a path: the first walker's pelvis path moved
sideways into the next free place beside it (left, right, then further out), followed through
the sampler's explicit guidance like a drawn path, so the body is the model's own walk at the
leader's pace.
"""

from __future__ import annotations

import re

import numpy as np

from . import motion
from .conditioning import pelvis_ground
from .floor import smoothed

SPACING = 1.0  # metres between neighbours' pelvises (the synthetic pairs hold 0.8-1.4 m)
MIN_TRAVEL = 0.5  # metres: a first person who travels less is not leading a walk
TURN_SMOOTHING = 15.0  # frames (σ) over which the leader's facing is averaged
_ABREAST = re.compile(
    r"\b(?:side[\s-]by[\s-]side|abreast|alongside|shoulder[\s-]to[\s-]shoulder)\b", re.IGNORECASE
)


def side_by_side(text: str) -> bool:
    """Whether a text says its people go side by side ("walk side by side", "march abreast",
    "jog alongside each other")."""
    return bool(_ABREAST.search(text))


def place(index: int) -> int:
    """Signed place beside the leader of its ``index``-th follower (1, 2, ...): 1 on its left,
    -1 on its right, then 2, -2 and so on."""
    if index < 1:
        raise ValueError(f"followers count from 1, got {index}")
    return (index + 1) // 2 * (1 if index % 2 else -1)


def beside(leader: np.ndarray, index: int, frames: int) -> np.ndarray | None:
    """The ground path [frames, 2] (model frame, NaN where free) of the ``index``-th follower of
    ``leader`` (features [T, 262]): the leader's pelvis path moved ``SPACING`` times its place
    along the leader's left. None when the leader does not walk anywhere."""
    path = pelvis_ground(leader)
    if np.linalg.norm(path[-1] - path[0]) < MIN_TRAVEL:
        return None
    forward = motion.facing(motion.positions_from_features(leader))[:, [0, 2]]
    forward = smoothed(forward, TURN_SMOOTHING)
    forward /= np.linalg.norm(forward, axis=1, keepdims=True)
    left = np.stack([forward[:, 1], -forward[:, 0]], -1)  # +Y up: facing +Z, the left is +X
    out = np.full((frames, 2), np.nan)
    n = min(frames, len(path))
    out[:n] = path[:n] + SPACING * place(index) * left[:n]
    return out
