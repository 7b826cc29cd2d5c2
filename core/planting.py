"""Foot planting: a generated foot that is down is held still, and the leg is re-solved to reach
it, so feet do not slide where the network lets them (most after a path pulled the body along).

A foot is down where its contact channel says so or where it moves as a planted foot does by the
data's own rule (``contacts_with_kinematics``: low and slow, as core.motion.foot_contacts labels
the training clips): the network's channels miss most of the frames where a generated toe slides
on the floor. Over every stance (the spans where the ankle or the toe is down; spans a flicker
apart are one) the ankle is held while its contact is on, and the toe where the toe alone is down
(the heel lifting or not yet down); where one hands over to the other the newly held joint stays
where it was, so a roll from heel to toe does not jump. The foot moves rigidly with the held
joint, eased in and out, and from one stance straight into the next when they are close (no pop
where one contact hands over to the next); the leg is re-solved by a two-bone IK in its own bend
plane (hip fixed, bone lengths kept). Positions are model space [F, 22, 3], Y up.
"""

from __future__ import annotations

import numpy as np

from .motion import facing, foot_contacts
from .rotations import normalize
from .skeleton import JOINT_INDEX as J

LEGS = (
    (J["left_hip"], J["left_knee"], J["left_ankle"], J["left_foot"]),
    (J["right_hip"], J["right_knee"], J["right_ankle"], J["right_foot"]),
)
# Contact channels follow core.skeleton.FOOT_JOINTS: left ankle, left toe, right ankle, right toe.
ANKLE_CONTACT_CHANNELS = (0, 2)
TOE_CONTACT_CHANNELS = (1, 3)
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


def hold_offsets(spans, ankle: np.ndarray, toe: np.ndarray, toe_held: np.ndarray) -> np.ndarray:
    """Ground offsets [F, 2] that hold the foot still over each stance of ``spans``: the held joint
    (the toe on the frames of ``toe_held``, else the ankle) at the mean ground position of the
    stance's first hold, and each later hold's joint where it was on the frame before (the foot
    rolls about it without a jump). ``ankle``, ``toe``: ground positions [F, 2]; 0 outside spans."""
    offset = np.zeros_like(np.asarray(ankle, dtype=np.float64))
    for first, last in spans:
        start = first
        while start <= last:
            end = start
            while end < last and toe_held[end + 1] == toe_held[start]:
                end += 1
            joint = toe if toe_held[start] else ankle
            if start == first:
                target = joint[start : end + 1].mean(axis=0)
            else:
                target = joint[start - 1] + offset[start - 1]
            offset[start : end + 1] = target - joint[start : end + 1]
            start = end + 1
    return offset


def plant_offsets(spans, hold: np.ndarray, blend: int = PLANT_BLEND_FRAMES) -> tuple[np.ndarray, np.ndarray]:
    """(ground offsets [F, 2], weights [F]): ``hold`` (``hold_offsets``) inside the spans, eased.

    Between two spans too close for an ease out and an ease in, the offset eases from one span's
    offset to the next (one contact hands over to the next without a jump); elsewhere it eases in
    and out (``_ease_frames``)."""
    F = len(hold)
    offset, weight = np.zeros((F, 2)), np.zeros(F)
    for first, last in spans:
        offset[first : last + 1] = hold[first : last + 1]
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


def contacts_with_kinematics(positions: np.ndarray, contacts: np.ndarray) -> np.ndarray:
    """Contacts [F, 4]: the network's, and on where a foot joint of ``positions`` (model space,
    metres) is low and slow by the rule that labelled the training data (core.motion.foot_contacts)."""
    contacts = np.asarray(contacts, dtype=np.float64)
    F = len(positions)
    moved = np.zeros((F, contacts.shape[1]))
    if F > 1:
        moved[: F - 1] = foot_contacts(np.asarray(positions, dtype=np.float64))
        moved[F - 1] = moved[F - 2]
    n = min(F, len(contacts))
    moved[:n] = np.maximum(contacts[:n], moved[:n])
    return moved


def plant_positions(
    positions: np.ndarray, contacts: np.ndarray, blend: int = PLANT_BLEND_FRAMES
) -> np.ndarray:
    """Joint positions [F, 22, 3] (model space) with each foot held still over its stances (the
    ankle while its contact is on, else the toe) and the leg re-solved by two-bone IK (hip fixed,
    bone lengths and bend plane kept)."""
    P = np.array(positions, dtype=np.float64, copy=True)
    F = P.shape[0]
    contacts = np.asarray(contacts, dtype=np.float64)[:F]
    if contacts.shape[0] < F:  # a contact track one frame short (features drop the last frame)
        contacts = np.concatenate([contacts, np.zeros((F - contacts.shape[0], contacts.shape[1]))])
    forward = facing(P)
    for (hip, knee, ankle, toe), a_ch, t_ch in zip(
        LEGS, ANKLE_CONTACT_CHANNELS, TOE_CONTACT_CHANNELS, strict=True
    ):
        heel_down = contacts[:, a_ch] > CONTACT_THRESHOLD
        toe_down = contacts[:, t_ch] > CONTACT_THRESHOLD
        toe_held = toe_down & ~heel_down
        for t in range(1, F):  # a flicker merged into a stance keeps the joint held before it
            if not (heel_down[t] or toe_down[t]):
                toe_held[t] = toe_held[t - 1]
        ground, toe_ground = P[:, ankle, [0, 2]], P[:, toe, [0, 2]]
        held_ground = np.where(toe_held[:, None], toe_ground, ground)
        reach = np.median(
            np.linalg.norm(P[:, knee] - P[:, hip], axis=-1)
            + np.linalg.norm(P[:, ankle] - P[:, knee], axis=-1)
        )
        spans = [
            (first, last)
            for first, last in contact_spans(heel_down | toe_down)
            if _slide(held_ground[first : last + 1]) <= reach
        ]
        hold = hold_offsets(spans, ground, toe_ground, toe_held)
        offset, weight = plant_offsets(spans, hold, blend)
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
