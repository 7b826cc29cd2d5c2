"""Foot planting: a generated foot that the contacts say is down is held still, and the leg is
re-solved to reach it, so feet do not slide where the network lets them (most after a path pulled
the body along).

Over every span where an ankle's contact channel is on (spans a flicker apart are one), the ankle
is held at the span's mean ground position, eased in and out, and from one span straight into the
next when they are close (no pop where one contact hands over to the next); the leg is re-solved
by a two-bone IK in its own bend plane (hip fixed, bone lengths kept). Positions are model space
[F, 22, 3], Y up.
"""

from __future__ import annotations

import numpy as np

from .motion import facing
from .rotations import normalize
from .skeleton import JOINT_INDEX as J

LEGS = (
    (J["left_hip"], J["left_knee"], J["left_ankle"], J["left_foot"]),
    (J["right_hip"], J["right_knee"], J["right_ankle"], J["right_foot"]),
)
# Contact channels follow core.skeleton.FOOT_JOINTS: left ankle, left toe, right ankle, right toe.
ANKLE_CONTACT_CHANNELS = (0, 2)
PLANT_BLEND_FRAMES = 4
PLANT_EASE_STEP = 0.03  # metres a frame an eased foot may move on top of its own motion
PLANT_EASE_MAX = 15  # frames
PLANT_MERGE_GAP = 2  # frames: contacts this close are one
CONTACT_THRESHOLD = 0.5
PLANT_MAX_STEP = 0.08  # metres a frame the planting correction may change (2.4 m/s at 30 fps)


def contact_spans(down: np.ndarray, merge: int = PLANT_MERGE_GAP) -> list[tuple[int, int]]:
    """(first, last) frames of each stretch where ``down`` [F] holds; stretches at most ``merge``
    frames apart are one contact (a flicker of the contact channel, not a step)."""
    edges = np.diff(np.concatenate([[0], np.asarray(down, dtype=np.int8), [0]]))
    spans: list[tuple[int, int]] = []
    for first, last in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1, strict=True):
        if spans and first - spans[-1][1] - 1 <= merge:
            spans[-1] = (spans[-1][0], int(last))
        else:
            spans.append((int(first), int(last)))
    return spans


def rate_limited(correction: np.ndarray, step: float = PLANT_MAX_STEP) -> np.ndarray:
    """The per-frame ground correction [F, 2] changed by at most ``step`` metres a frame: where
    two plants meet too close for an ease (or a held foot lets go far from its own path) the foot
    catches up over a few frames instead of jumping."""
    out = np.array(correction, dtype=np.float64, copy=True)
    for t in range(1, len(out)):
        change = out[t] - out[t - 1]
        norm = float(np.hypot(*change))
        if norm > step:
            out[t] = out[t - 1] + change * (step / norm)
    return out


def _slide(ground: np.ndarray) -> float:
    """How far [m] a foot strays from its mean ground position over a span: beyond a leg's length
    the contact flag is wrong (a body dragged along a path with its foot "down"), and holding the
    foot there would stretch the leg out of its pose, so such a span is left as generated."""
    return float(np.linalg.norm(ground - ground.mean(axis=0), axis=-1).max())


def _ease(a):
    return 0.5 - 0.5 * np.cos(np.pi * np.asarray(a, dtype=np.float64))


def _ease_frames(offset: np.ndarray, blend: int) -> int:
    """Frames to ease an offset in or out: ``blend``, or more so the eased foot never moves
    faster than ``PLANT_EASE_STEP`` a frame on top of its own motion (a cosine ease peaks at
    π/2 times its mean rate)."""
    need = int(np.ceil(0.5 * np.pi * float(np.linalg.norm(offset)) / PLANT_EASE_STEP))
    return int(np.clip(need, blend, PLANT_EASE_MAX))


def plant_offsets(
    spans, ground: np.ndarray, blend: int = PLANT_BLEND_FRAMES
) -> tuple[np.ndarray, np.ndarray]:
    """(ground offsets [F, 2], weights [F]) that move the foot onto each span's mean position.

    Inside a span the offset holds the foot still; between two spans too close for an ease out
    and an ease in, it eases from one span's offset to the next (one contact hands over to the
    next without a jump); elsewhere it eases in and out (``_ease_frames``)."""
    F = len(ground)
    offset, weight = np.zeros((F, 2)), np.zeros(F)
    for first, last in spans:
        offset[first : last + 1] = ground[first : last + 1].mean(axis=0) - ground[first : last + 1]
        weight[first : last + 1] = 1.0
    for k, (first, last) in enumerate(spans):
        n_in = _ease_frames(offset[first], blend)
        n_out = _ease_frames(offset[last], blend)
        prev = spans[k - 1][1] if k > 0 else None
        if prev is None or first - prev - 1 >= _ease_frames(offset[prev], blend) + n_in:
            u = np.arange(max(0, first - n_in), first)  # ease in (else the hand-over reaches it)
            offset[u], weight[u] = offset[first], _ease(1 - (first - u) / (n_in + 1))
        if k + 1 < len(spans):
            nxt = spans[k + 1][0]
            if nxt - last - 1 < n_out + _ease_frames(offset[nxt], blend):
                u = np.arange(last + 1, nxt)
                a = _ease((u - last) / (nxt - last))[:, None]
                offset[u] = (1 - a) * offset[last] + a * offset[nxt]
                weight[u] = 1.0
                continue
        u = np.arange(last + 1, min(F, last + n_out + 1))  # ease out
        offset[u], weight[u] = offset[last], _ease(1 - (u - last) / (n_out + 1))
    return offset, weight


def plant_positions(
    positions: np.ndarray, contacts: np.ndarray, blend: int = PLANT_BLEND_FRAMES
) -> np.ndarray:
    """Joint positions [F, 22, 3] (model space) with each ankle held still over its contact spans
    and the leg re-solved by two-bone IK (hip fixed, bone lengths and bend plane kept)."""
    P = np.array(positions, dtype=np.float64, copy=True)
    F = P.shape[0]
    contacts = np.asarray(contacts, dtype=np.float64)[:F]
    if contacts.shape[0] < F:  # a contact track one frame short (features drop the last frame)
        contacts = np.concatenate([contacts, np.zeros((F - contacts.shape[0], contacts.shape[1]))])
    forward = facing(P)
    for (hip, knee, ankle, toe), channel in zip(LEGS, ANKLE_CONTACT_CHANNELS, strict=True):
        ground = P[:, ankle, [0, 2]]
        reach = np.median(
            np.linalg.norm(P[:, knee] - P[:, hip], axis=-1)
            + np.linalg.norm(P[:, ankle] - P[:, knee], axis=-1)
        )
        spans = [
            (first, last)
            for first, last in contact_spans(contacts[:, channel] > CONTACT_THRESHOLD)
            if _slide(ground[first : last + 1]) <= reach
        ]
        offset, weight = plant_offsets(spans, ground, blend)
        correction = rate_limited(weight[:, None] * offset)
        frames = np.nonzero(np.abs(correction).sum(-1) > 0)[0]
        if frames.size == 0:
            continue
        H, K, A = P[frames, hip], P[frames, knee], P[frames, ankle]
        goal = A.copy()
        goal[:, [0, 2]] += correction[frames]
        l1 = np.linalg.norm(K - H, axis=-1)
        l2 = np.linalg.norm(A - K, axis=-1)
        P[frames, knee], goal = two_bone_ik(H, goal, l1, l2, K - H, forward[frames])
        shift = goal - A
        P[frames, ankle] = goal
        P[frames, toe] += shift
    return P


def two_bone_ik(
    hip: np.ndarray, goal: np.ndarray, l1, l2, bend: np.ndarray, fallback: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(knee, ankle) [N, 3] of a leg of bone lengths ``l1``, ``l2`` from ``hip`` towards ``goal``:
    the ankle on the goal where the leg reaches it (else as near as it does), the knee bent towards
    ``bend`` (a vector from the hip, e.g. to the knee it had), or ``fallback`` where the leg was
    straight."""
    reach = goal - hip
    d = np.linalg.norm(reach, axis=-1)
    d_clamped = np.clip(d, np.abs(l1 - l2) + 1e-6, (l1 + l2) * (1 - 1e-6))
    u_dir = reach / np.maximum(d, 1e-9)[:, None]
    ankle = hip + u_dir * d_clamped[:, None]
    pole = bend - (bend * u_dir).sum(-1, keepdims=True) * u_dir
    side = fallback - (fallback * u_dir).sum(-1, keepdims=True) * u_dir
    straight = np.linalg.norm(pole, axis=-1) < 1e-4
    pole = normalize(np.where(straight[:, None], side, pole))
    cos_a = np.clip((l1**2 + d_clamped**2 - l2**2) / (2 * l1 * d_clamped), -1.0, 1.0)
    sin_a = np.sqrt(1 - cos_a**2)
    knee = hip + np.asarray(l1)[..., None] * (cos_a[:, None] * u_dir + sin_a[:, None] * pole)
    return knee, ankle
