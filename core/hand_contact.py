"""Partners' hands meet: a handshake's right hands, a dance hold's lead left and follower right.

The model does not bring two people's hands together: it learnt touching only from twelve salsa
pairs, and a generated handshake has the hands of each within 15 cm in 0-2 % of frames (real
salsa: 25 %). So, once both people are generated, the hands of an interaction that holds them
(``HOLDS``) are drawn to a point between the two people, each arm re-solved by two-bone IK from
its shoulder (the bones keep their lengths; the elbow bends the way it did), eased in and out
over ``EASE`` frames so no hand jumps:

* a handshake: right hand in right hand, at the middle of the clip (``SHAKE``), at the height of
  the lower of the two people's elbows;
* a dance hold: the lead's left hand in the follower's right wherever the two face each other
  (each within ``HOLD_FACING_DEG`` of the other) and their shoulders are within reach, for runs of
  at least ``MIN_HOLD`` frames.

An arm reaches as far as it can (straight at most); frames where the meeting point is beyond an
arm and a hand (``REACH_SHARE``) keep the arms as they were.
"""

from __future__ import annotations

import numpy as np

from . import layout, motion
from .planting import two_bone_ik
from .skeleton import JOINT_INDEX as J

ARMS = {
    "left": (J["left_shoulder"], J["left_elbow"], J["left_wrist"]),
    "right": (J["right_shoulder"], J["right_elbow"], J["right_wrist"]),
}
HAND_REACH = 0.4  # the palm is this share of the forearm past the wrist (the skeleton ends there)
HOLDS = {"shake hands": ("right", "right"), "dance": ("left", "right")}
SHAKE = (0.3, 0.8)  # the share of the clip the handshake spans
EASE = 15  # frames in and out (half a second: a reach, not a snap)
HOLD_FACING_DEG = 60.0
MIN_HOLD = 15
PALM_GAP = 0.03  # metres between each palm's goal and the meeting point
PALM_ITERATIONS = 4
REACH_SHARE = 1.2  # of the arm's length: the farthest meeting point (the palm is past the wrist)


def _eased(on: np.ndarray) -> np.ndarray:
    """Weights [T] in [0, 1]: 1 on the frames of ``on``, ramping over ``EASE`` frames outside."""
    t = np.arange(len(on))
    idx = np.flatnonzero(on)
    if not len(idx):
        return np.zeros(len(on))
    d = np.abs(t[:, None] - idx[None]).min(1)
    w = np.clip(1 - d / EASE, 0, 1)
    return 0.5 - 0.5 * np.cos(np.pi * w)


def _runs(on: np.ndarray, shortest: int) -> np.ndarray:
    """``on`` without its runs shorter than ``shortest`` frames."""
    out = np.zeros_like(on)
    start = None
    for i, v in enumerate(np.append(on, False)):
        if v and start is None:
            start = i
        elif not v and start is not None:
            if i - start >= shortest:
                out[start:i] = True
            start = None
    return out


def _facing_each_other(a: np.ndarray, b: np.ndarray, within_deg: float) -> np.ndarray:
    def faces(p, q):
        to = q[:, 0] - p[:, 0]
        to[:, 1] = 0
        to /= np.maximum(np.linalg.norm(to, axis=-1, keepdims=True), 1e-9)
        return (motion.facing(p) * to).sum(-1) >= np.cos(np.radians(within_deg))

    return faces(a, b) & faces(b, a)


def _arm_length(p: np.ndarray, arm: tuple[int, int, int]) -> np.ndarray:
    s, e, w = arm
    return np.linalg.norm(p[:, e] - p[:, s], axis=-1) + np.linalg.norm(p[:, w] - p[:, e], axis=-1)


def _reach(p: np.ndarray, arm, palm: np.ndarray, weight: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """``p`` with the arm's elbow and wrist re-solved so that its palm comes to ``palm`` [T, 3] by
    ``weight`` (the wrist goal corrected a few times for where the bent forearm points the palm)."""
    s, e, w = arm
    use = (weight > 0) & ok
    if not use.any():
        return p
    out = p.copy()
    start = p[:, w] + HAND_REACH * (p[:, w] - p[:, e])
    target = start + (palm - start) * weight[:, None]
    l1 = np.linalg.norm(p[:, e] - p[:, s], axis=-1)
    l2 = np.linalg.norm(p[:, w] - p[:, e], axis=-1)
    down = np.broadcast_to(np.array([0.0, -1.0, 0.0]), target.shape)
    goal, elbow, wrist = target - (start - p[:, w]), p[:, e], p[:, w]
    for _ in range(PALM_ITERATIONS):
        elbow, wrist = two_bone_ik(p[:, s], goal, l1, l2, elbow - p[:, s], down)
        goal = goal + target - (wrist + HAND_REACH * (wrist - elbow))
    out[use, e], out[use, w] = elbow[use], wrist[use]
    return out


def meeting(a: np.ndarray, b: np.ndarray, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """(weights [T], meeting points [T, 3]) of two people's positions for ``kind`` of ``HOLDS``."""
    side_a, side_b = HOLDS[kind]
    arm_a, arm_b = ARMS[side_a], ARMS[side_b]
    n = len(a)
    point = 0.5 * (a[:, arm_a[0]] + b[:, arm_b[0]])
    if kind == "shake hands":
        point[:, 1] = np.minimum(a[:, arm_a[1], 1], b[:, arm_b[1], 1])
        on = np.zeros(n, dtype=bool)
        on[int(SHAKE[0] * n) : int(SHAKE[1] * n)] = True
    else:  # a hold at the height between shoulders and elbows
        point[:, 1] = 0.5 * (point[:, 1] + 0.5 * (a[:, arm_a[1], 1] + b[:, arm_b[1], 1]))
        on = _facing_each_other(a, b, HOLD_FACING_DEG)
    reachable = (np.linalg.norm(point - a[:, arm_a[0]], axis=-1) <= REACH_SHARE * _arm_length(a, arm_a)) & (
        np.linalg.norm(point - b[:, arm_b[0]], axis=-1) <= REACH_SHARE * _arm_length(b, arm_b)
    )
    return _eased(_runs(on & reachable, MIN_HOLD if kind == "dance" else 1)), point


def join(a_feats: np.ndarray, b_feats: np.ndarray, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """Both people's features [T, 262] (one frame) with the hands of ``kind`` brought together
    where they reach; features of an interaction that holds no hands come back as they are."""
    if kind not in HOLDS:
        return a_feats, b_feats
    n = min(len(a_feats), len(b_feats))
    a = motion.positions_from_features(a_feats[:n]).astype(np.float64)
    b = motion.positions_from_features(b_feats[:n]).astype(np.float64)
    weight, point = meeting(a, b, kind)
    if not weight.any():
        return a_feats, b_feats
    arm_a, arm_b = ARMS[HOLDS[kind][0]], ARMS[HOLDS[kind][1]]
    across = b[:, 0] - a[:, 0]
    across[:, 1] = 0
    across /= np.maximum(np.linalg.norm(across, axis=-1, keepdims=True), 1e-9)
    ok = weight > 0
    a2 = _reach(a, arm_a, point - PALM_GAP * across, weight, ok)
    b2 = _reach(b, arm_b, point + PALM_GAP * across, weight, ok)
    return _with_positions(a_feats, a2), _with_positions(b_feats, b2)


def _with_positions(feats: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """``feats`` with its first len(positions) frames' joint positions (and their velocities)."""
    out = feats.copy()
    n = len(positions)
    out[:n, layout.POSITIONS] = positions.reshape(n, -1)
    vel = np.diff(np.concatenate([positions, positions[-1:]]), axis=0)
    if n < len(feats):  # the step to the next frame, which keeps its place
        vel[-1] = motion.positions_from_features(feats[n : n + 1])[0] - positions[-1]
    else:  # the last frame's step is not known from positions: kept as it was
        vel[-1] = feats[n - 1, layout.VELOCITIES].reshape(-1, 3)
    out[:n, layout.VELOCITIES] = vel.reshape(n, -1)
    return out
