"""A person who walks over to someone arrives in front of them.

The interaction module has not learnt approaching from the synthetic walk-over pairs: after
8,000 stage-2 steps on them, "a person walks over to them" still starts next to the other person
and walks away, ending 6-7 m off. So a prompt that says so is made true by where the walk is put:
the whole walk, unchanged, is turned about the vertical and moved so that it ends ``DISTANCE`` in
front of the person it walks to, travelling towards their front. A rigid move keeps the body, its
speeds and its facing along its travel; only where the walk happens changes.
"""

from __future__ import annotations

import re

import numpy as np

from . import motion
from .conditioning import pelvis_ground
from .rotations import heading_of, y_rotation

DISTANCE = 1.0  # metres between the pelvises at the end, as the walk-over pairs end
MIN_TRAVEL = 0.5  # metres: a person who travels less is not walking anywhere; left as it is
ARRIVAL_FRAMES = 30  # the travel direction is the last second's
_WHO = (
    r"(them|him|her|me|us|you|someone|somebody|each other|the other(?: person| one)?"
    r"|the (?:man|woman|person|people|group|crowd|others?|friend|partner))"
)
_APPROACH = re.compile(
    rf"\b(?:approach(?:es|ing)?\s+{_WHO}"
    rf"|(?:walk|run|jog|come|go|head|stroll|hurr(?:y|ie)|step|move|wander|rush|dash)(?:s|es|ing)?"
    rf"\s+(?:over\s+|up\s+|across\s+)?(?:to|towards?|up\s+to)\s+{_WHO})\b",
    re.IGNORECASE,
)


def approaches(text: str) -> bool:
    """Whether a prompt says its person goes up to someone ("walks over to them", "approaches
    the others", "runs towards her")."""
    return bool(_APPROACH.search(text))


def arrive(walker: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``walker``'s features [T, 262] moved rigidly so that its last frame's pelvis is
    ``DISTANCE`` in front of ``target``'s (features [T', 262], same frame) at that moment, its
    last second of travel heading at the target's front. A walker that travels less than
    ``MIN_TRAVEL`` is returned as it is."""
    path = pelvis_ground(walker)
    if np.linalg.norm(path[-1] - path[0]) < MIN_TRAVEL:
        return walker
    tail = path[-min(ARRIVAL_FRAMES, len(path)) :]
    travel = tail[-1] - tail[0] if np.linalg.norm(tail[-1] - tail[0]) > 1e-3 else path[-1] - path[0]
    end = min(len(walker), len(target)) - 1
    other = motion.positions_from_features(target[end])
    front = motion.facing(other)  # a unit ground direction [3]
    goal = other[0, [0, 2]] + DISTANCE * front[[0, 2]]
    # Turn the walk about the vertical so its arrival travels along -front (towards their front).
    turn = heading_of(-front) - heading_of(np.array([travel[0], 0.0, travel[1]]))
    R = y_rotation(turn)
    moved_end = R @ np.array([path[end, 0], 0.0, path[end, 1]])
    shift = np.array([goal[0] - moved_end[0], 0.0, goal[1] - moved_end[2]])
    return motion.rigid(walker, R, shift)
