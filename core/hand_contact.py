"""Partners' hands meet: a handshake's right hands, a dance hold's lead left and follower right.

The model does not bring two people's hands together: it learnt touching only from twelve salsa
pairs, and a generated handshake has the hands of each within 15 cm in 0-2 % of frames (real
salsa: 25 %). So the later person's hand of an interaction that holds hands (``HOLDS``) takes the
first person's, the arm re-solved by two-bone IK from its shoulder (the bones keep their lengths;
the elbow bends the way it did), eased in and out over ``EASE`` frames so no hand jumps. The
first person is never changed by a later one, only by its own interaction:

* a handshake: the first person holds the right hand out (``offer``) over the middle of the clip
  (``SHAKE``), before the partner is sampled, and the partner's right hand takes it;
* a dance hold: the follower's right hand takes the lead's left wherever the two face each other
  (each within ``HOLD_FACING_DEG`` of the other) and it reaches, for runs of at least ``MIN_HOLD``
  frames.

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


def faces_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per frame, degrees between ``a``'s facing and the ground direction from ``a`` to ``b``
    (positions [F, 22, 3])."""
    to = b[:, 0] - a[:, 0]
    to[:, 1] = 0
    to /= np.maximum(np.linalg.norm(to, axis=-1, keepdims=True), 1e-9)
    return np.degrees(np.arccos(np.clip((motion.facing(a) * to).sum(-1), -1.0, 1.0)))


def _facing_each_other(a: np.ndarray, b: np.ndarray, within_deg: float) -> np.ndarray:
    return (faces_angle(a, b) <= within_deg) & (faces_angle(b, a) <= within_deg)


def palm(p: np.ndarray, arm) -> np.ndarray:
    """The palm [F, 3] of ``arm`` (shoulder, elbow, wrist): past the wrist along the forearm."""
    return p[:, arm[2]] + HAND_REACH * (p[:, arm[2]] - p[:, arm[1]])


def _arm_length(p: np.ndarray, arm: tuple[int, int, int]) -> np.ndarray:
    s, e, w = arm
    return np.linalg.norm(p[:, e] - p[:, s], axis=-1) + np.linalg.norm(p[:, w] - p[:, e], axis=-1)


def _reach(p: np.ndarray, arm, to: np.ndarray, weight: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """``p`` with the arm's elbow and wrist re-solved so that its palm comes to ``to`` [T, 3] by
    ``weight`` (the wrist goal corrected a few times for where the bent forearm points the palm)."""
    s, e, w = arm
    use = (weight > 0) & ok
    if not use.any():
        return p
    out = p.copy()
    start = palm(p, arm)
    target = start + (to - start) * weight[:, None]
    l1 = np.linalg.norm(p[:, e] - p[:, s], axis=-1)
    l2 = np.linalg.norm(p[:, w] - p[:, e], axis=-1)
    down = np.broadcast_to(np.array([0.0, -1.0, 0.0]), target.shape)
    goal, elbow, wrist = target - (start - p[:, w]), p[:, e], p[:, w]
    for _ in range(PALM_ITERATIONS):
        elbow, wrist = two_bone_ik(p[:, s], goal, l1, l2, elbow - p[:, s], down)
        goal = goal + target - (wrist + HAND_REACH * (wrist - elbow))  # the palm now
    out[use, e], out[use, w] = elbow[use], wrist[use]
    return out


def _shaking(n: int) -> np.ndarray:
    on = np.zeros(n, dtype=bool)
    on[int(SHAKE[0] * n) : int(SHAKE[1] * n)] = True
    return on


def offer(feats: np.ndarray, distance: float) -> np.ndarray:
    """The first person's features with the right hand held out for a handshake over the middle
    of the clip: half ``distance`` in front of the chest, at elbow height. It depends on that person
    alone, so a later person's motion never changes an earlier one."""
    p = motion.positions_from_features(feats).astype(np.float64)
    arm = ARMS["right"]
    ahead = motion.facing(p)
    point = p[:, arm[0]] + 0.5 * distance * ahead
    point[:, 1] = p[:, arm[1], 1]
    weight = _eased(_shaking(len(p)))
    return _with_positions(feats, _reach(p, arm, point, weight, weight > 0))


def meeting(a: np.ndarray, b: np.ndarray, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """(weights [T], points [T, 3]) where ``b``'s hand of ``kind`` takes ``a``'s: ``a``'s palm,
    on the frames of the hold where ``b``'s arm reaches it."""
    side_a, side_b = HOLDS[kind]
    arm_a, arm_b = ARMS[side_a], ARMS[side_b]
    point = palm(a, arm_a)
    on = _shaking(len(a)) if kind == "shake hands" else _facing_each_other(a, b, HOLD_FACING_DEG)
    reachable = np.linalg.norm(point - b[:, arm_b[0]], axis=-1) <= REACH_SHARE * _arm_length(b, arm_b)
    return _eased(_runs(on & reachable, MIN_HOLD if kind == "dance" else 1)), point


def take(a_feats: np.ndarray, b_feats: np.ndarray, kind: str) -> np.ndarray:
    """``b``'s features [T, 262] with its hand of ``kind`` on ``a``'s where it reaches; ``a`` (an
    earlier person) is never changed. An interaction that holds no hands leaves ``b`` as it is."""
    if kind not in HOLDS:
        return b_feats
    n = min(len(a_feats), len(b_feats))
    a = motion.positions_from_features(a_feats[:n]).astype(np.float64)
    b = motion.positions_from_features(b_feats[:n]).astype(np.float64)
    weight, point = meeting(a, b, kind)
    if not weight.any():
        return b_feats
    toward = b[:, 0] - a[:, 0]
    toward[:, 1] = 0
    toward /= np.maximum(np.linalg.norm(toward, axis=-1, keepdims=True), 1e-9)
    b2 = _reach(b, ARMS[HOLDS[kind][1]], point + PALM_GAP * toward, weight, weight > 0)
    return _with_positions(b_feats, b2)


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
