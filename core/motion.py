"""The InterGen 262-d per-person representation: encode, decode, IK/FK, canonical frames, mirroring.

Positions are [T, 22, 3] in metres, Y up. Features are [T-1, 262] (reference §1.3-1.4): the last
input frame is consumed by the forward-difference velocities and contacts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import layout
from .floor import smoothed
from .rotations import (
    frame_from_vectors,
    heading_of,
    matrix_to_6d,
    normalize,
    shortest_arc,
    sixd_to_matrix,
    y_rotation,
)
from .skeleton import (
    CHILDREN,
    FOOT_HEIGHT_THRESHOLDS,
    FOOT_JOINTS,
    FOOT_VELOCITY_THRESHOLD,
    MIRROR_INDEX,
    NUM_JOINTS,
    PARENTS,
    REST_OFFSETS,
)

UP = np.array([0.0, 1.0, 0.0])
# The two joints with several children take their frame from two child bones:
# (joint, primary child, secondary = left child minus right child).
BRANCH_FRAMES = {0: (3, 1, 2), 9: (12, 13, 14)}
# Canonical frame of a branch in rest pose: primary bone along +Y, left-minus-right along +X.
_BRANCH_REST = frame_from_vectors(UP, np.array([1.0, 0.0, 0.0]))


# ---------------------------------------------------------------------------------------------
# Canonical frames


@dataclass
class CanonicalFrame:
    """A ground-plane rigid transform: canonical = Ry(-heading) @ (world - origin)."""

    heading: float
    origin: np.ndarray  # (x, floor height, z)

    def to_canonical(self, points: np.ndarray) -> np.ndarray:
        return (np.asarray(points) - self.origin) @ y_rotation(-self.heading).T

    def to_world(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(points) @ y_rotation(self.heading).T + self.origin


def facing(positions: np.ndarray) -> np.ndarray:
    """Ground-plane forward direction [..., 3] from the hips (reference §1.3 4d)."""
    across = normalize(positions[..., 2, :] - positions[..., 1, :])
    return normalize(np.cross(UP, across))


def canonical_frame(positions: np.ndarray) -> CanonicalFrame:
    """The frame in which this person stands on y=0 at frame 0's pelvis, facing +Z."""
    p0 = positions[0, 0]
    floor = float(positions[..., 1].min())
    return CanonicalFrame(float(heading_of(facing(positions[0]))), np.array([p0[0], floor, p0[2]]))


# ---------------------------------------------------------------------------------------------
# Inverse and forward kinematics


def fit_offsets(positions: np.ndarray) -> np.ndarray:
    """Rest offsets [22, 3] that let FK reproduce these positions: canonical T-pose directions with
    this motion's median bone lengths, and branch bones (hips, spine1, neck, collars) measured in
    their parent's two-bone frame, so a rigid pelvis or shoulder girdle is reproduced exactly."""
    offsets = REST_OFFSETS.copy()
    lengths = np.median(np.linalg.norm(positions[:, 1:] - positions[:, list(PARENTS[1:])], axis=-1), axis=0)
    offsets[1:] = normalize(REST_OFFSETS[1:]) * lengths[:, None]
    for j, (primary, left, right) in BRANCH_FRAMES.items():
        frame = frame_from_vectors(
            positions[:, primary] - positions[:, j], positions[:, left] - positions[:, right]
        )
        for c in CHILDREN[j]:
            local = np.einsum("tji,tj->ti", frame, positions[:, c] - positions[:, j])
            offsets[c] = _BRANCH_REST @ np.median(local, axis=0)
    return offsets


def inverse_kinematics(positions: np.ndarray, offsets: np.ndarray = REST_OFFSETS) -> np.ndarray:
    """Local rotations [T, 22, 3, 3] (joint 0: the pelvis in world) that pose the rest skeleton so
    every bone points where the positions say. Single-child joints take the shortest arc (no twist);
    leaves (toes, head, wrists) keep the identity."""
    T = positions.shape[0]
    local = np.tile(np.eye(3), (T, NUM_JOINTS, 1, 1))
    world = np.empty_like(local)
    for j in range(NUM_JOINTS):
        parent_world = world[:, PARENTS[j]] if j else np.tile(np.eye(3), (T, 1, 1))
        if j in BRANCH_FRAMES:
            primary, left, right = BRANCH_FRAMES[j]
            posed = frame_from_vectors(
                positions[:, primary] - positions[:, j], positions[:, left] - positions[:, right]
            )
            rest = frame_from_vectors(offsets[primary], offsets[left] - offsets[right])
            world[:, j] = posed @ rest.T
            local[:, j] = np.swapaxes(parent_world, -1, -2) @ world[:, j]
        elif CHILDREN[j]:
            child = CHILDREN[j][0]
            bone = np.einsum("tji,tj->ti", parent_world, positions[:, child] - positions[:, j])
            local[:, j] = shortest_arc(np.broadcast_to(offsets[child], bone.shape), bone)
            world[:, j] = parent_world @ local[:, j]
        else:
            world[:, j] = parent_world
    return local


def forward_kinematics(
    rotations: np.ndarray, root: np.ndarray, offsets: np.ndarray = REST_OFFSETS
) -> np.ndarray:
    """Global positions [T, 22, 3] from local rotations [T, 22, 3, 3] and root positions [T, 3]."""
    T = rotations.shape[0]
    world = np.empty_like(rotations)
    positions = np.empty((T, NUM_JOINTS, 3))
    world[:, 0] = rotations[:, 0]
    positions[:, 0] = root
    for j in range(1, NUM_JOINTS):
        p = PARENTS[j]
        world[:, j] = world[:, p] @ rotations[:, j]
        positions[:, j] = positions[:, p] + world[:, p] @ offsets[j]
    return positions


# ---------------------------------------------------------------------------------------------
# Features


def foot_contacts(positions: np.ndarray) -> np.ndarray:
    """Binary contacts [T-1, 4] (reference §1.3 4e): slow and low."""
    feet = positions[:, list(FOOT_JOINTS)]
    speed2 = ((feet[1:] - feet[:-1]) ** 2).sum(-1)
    low = feet[:-1, :, 1] < np.array(FOOT_HEIGHT_THRESHOLDS)
    return ((speed2 < FOOT_VELOCITY_THRESHOLD) & low).astype(np.float32)


def features_from_positions(positions: np.ndarray) -> np.ndarray:
    """[T, 22, 3] positions already in the wanted frame -> [T-1, 262] features."""
    positions = np.asarray(positions, dtype=np.float64)
    T = positions.shape[0]
    rot6d = matrix_to_6d(inverse_kinematics(positions)[:, 1:]).reshape(T, -1)
    out = np.concatenate(
        [
            positions[:-1].reshape(T - 1, -1),
            (positions[1:] - positions[:-1]).reshape(T - 1, -1),
            rot6d[:-1],
            foot_contacts(positions),
        ],
        axis=-1,
    )
    return out.astype(np.float32)


def encode(positions: np.ndarray) -> tuple[np.ndarray, CanonicalFrame]:
    """One person in its own canonical frame: features [T-1, 262] and the frame used."""
    frame = canonical_frame(positions)
    return features_from_positions(frame.to_canonical(positions)), frame


def encode_pair(reference: np.ndarray, other: np.ndarray) -> tuple[np.ndarray, np.ndarray, CanonicalFrame]:
    """Two people in the reference person's canonical frame (reference §1.3 step 5). Each keeps
    its own floor, as in the official pipeline."""
    frame = canonical_frame(reference)
    other_c = frame.to_canonical(other)
    other_c[..., 1] -= other_c[..., 1].min()
    return features_from_positions(frame.to_canonical(reference)), features_from_positions(other_c), frame


def positions_from_features(features: np.ndarray) -> np.ndarray:
    """[..., 262] -> [..., 22, 3]."""
    return np.asarray(features)[..., layout.POSITIONS].reshape(features.shape[:-1] + (NUM_JOINTS, 3))


def rotations_from_features(features: np.ndarray) -> np.ndarray:
    """The stored local rotations [..., 22, 3, 3]; joint 0 (not stored) is the identity."""
    rot = sixd_to_matrix(np.asarray(features)[..., layout.ROTATIONS].reshape(features.shape[:-1] + (21, 6)))
    eye = np.broadcast_to(np.eye(3), features.shape[:-1] + (1, 3, 3))
    return np.concatenate([eye, rot], axis=-3)


@dataclass
class Decoded:
    positions: np.ndarray  # [T, 22, 3]
    rotations: np.ndarray  # [T, 22, 3, 3], local; joint 0 in world
    offsets: np.ndarray  # [22, 3]
    contacts: np.ndarray  # [T, 4]


def decode(features: np.ndarray) -> Decoded:
    """Features -> positions straight from the vector, and rotations solved from those positions
    so that FK with ``offsets`` reproduces them (the stored 6D may disagree with generated
    positions; keying the solved rotations keeps the rig where the joints are)."""
    positions = positions_from_features(features).astype(np.float64)
    offsets = fit_offsets(positions)
    contacts = np.clip(np.asarray(features)[..., layout.CONTACTS], 0.0, 1.0)
    return Decoded(positions, inverse_kinematics(positions, offsets), offsets, contacts)


# ---------------------------------------------------------------------------------------------
# Rigid motions of feature sequences


def rigid(features: np.ndarray, rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """Apply a world rigid motion (x -> R x + t) to positions and velocities of [T, 262] features."""
    out = features.copy()
    pos = features[:, layout.POSITIONS].reshape(-1, 22, 3) @ rotation.T + translation
    vel = features[:, layout.VELOCITIES].reshape(-1, 22, 3) @ rotation.T
    out[:, layout.POSITIONS] = pos.reshape(len(out), -1)
    out[:, layout.VELOCITIES] = vel.reshape(len(out), -1)
    return out


def canonical_transform(reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of the rigid motion x -> R x + t that puts ``reference``'s first frame's pelvis over
    the origin, facing +Z."""
    pos0 = positions_from_features(reference[0])
    R = y_rotation(-heading_of(facing(pos0)))
    return R, -R @ np.array([pos0[0, 0], 0.0, pos0[0, 2]])


def recanonicalize(reference: np.ndarray, *others: np.ndarray) -> list[np.ndarray]:
    """Move everything so ``reference``'s first frame has its pelvis over the origin, facing +Z."""
    R, t = canonical_transform(reference)
    return [rigid(f, R, t) for f in (reference, *others)]


# ---------------------------------------------------------------------------------------------
# Mirroring

_CONTACT_MIRROR = [2, 3, 0, 1]
_ROT_MIRROR = [MIRROR_INDEX[j] - 1 for j in range(1, NUM_JOINTS)]


def mirror_positions(positions: np.ndarray) -> np.ndarray:
    """Left-right mirror about the YZ plane: negate x and swap left/right joints."""
    out = np.array(positions, copy=True)[..., list(MIRROR_INDEX), :]
    out[..., 0] *= -1
    return out


def mirror_features(features: np.ndarray) -> np.ndarray:
    """The same mirror in feature space (reference §1.3 M): 6D components 1, 2, 4 change sign."""
    f = np.asarray(features)
    lead = f.shape[:-1]
    pos = mirror_positions(f[..., layout.POSITIONS].reshape(lead + (NUM_JOINTS, 3)))
    vel = mirror_positions(f[..., layout.VELOCITIES].reshape(lead + (NUM_JOINTS, 3)))
    rot = f[..., layout.ROTATIONS].reshape(lead + (21, 6))[..., _ROT_MIRROR, :].copy()
    rot[..., [1, 2, 4]] *= -1
    con = f[..., layout.CONTACTS][..., _CONTACT_MIRROR]
    parts = [pos.reshape(lead + (-1,)), vel.reshape(lead + (-1,)), rot.reshape(lead + (-1,)), con]
    return np.concatenate(parts, axis=-1).astype(f.dtype)


# ---------------------------------------------------------------------------------------------
# Consistency of positions and velocities

RECONCILE_WEIGHT = 48.0  # velocity term against position term; measured on generated walks, dances, crowds
# Frames (σ) over which a joint's velocities, against the pelvis's, disagreeing with its positions
# is the velocities' bias rather than a step.
RECONCILE_DRIFT_SMOOTHING = 8.0


def reconcile(features: np.ndarray, weight: float = RECONCILE_WEIGHT) -> np.ndarray:
    """Features [T, 262] whose joint positions agree with their own velocity channels.

    The representation stores each joint twice: a global position and the step to the next frame.
    The network predicts both and they disagree, most at token boundaries (a token holds several
    frames): one-frame jumps of 5-40 cm in generated walks and dances. Per joint and axis this
    solves min Σ|p − p̂|² + weight·Σ|p(t+1) − p(t) − v̂(t)|², a tridiagonal system: slow motion
    follows the predicted positions, frame-to-frame steps follow the predicted velocities (a
    planted foot's are near zero). The velocity channels are then rewritten from the result.

    The velocities can be biased over many frames, each joint its own way; followed, a joint
    drifts off its position by about √weight frames of its bias at a clip's free end (legs of
    1.1 m, and re-posed on the skeleton a 10 s salsa dancer's pelvis sank 0.6 m in its last
    frames). So each joint's slow disagreement relative to the pelvis's (over more than
    ``RECONCILE_DRIFT_SMOOTHING`` frames) is taken out of its velocities first: the body keeps
    its shape, and the pelvis, whose path the whole body follows, is reconciled as it was.
    """
    f = np.array(features, dtype=np.float64, copy=True)
    T = len(f)
    if T < 3 or weight <= 0:
        return f.astype(np.asarray(features).dtype)
    P = f[:, layout.POSITIONS]
    V = f[:-1, layout.VELOCITIES]
    residual = (V - (P[1:] - P[:-1])).reshape(T - 1, -1, 3)
    V = V - smoothed(residual - residual[:, :1], RECONCILE_DRIFT_SMOOTHING).reshape(T - 1, -1)
    diag = np.full(T, 1.0 + 2.0 * weight)
    diag[[0, -1]] = 1.0 + weight
    A = np.diag(diag) - weight * (np.eye(T, k=1) + np.eye(T, k=-1))
    rhs = P.copy()
    rhs[:-1] -= weight * V
    rhs[1:] += weight * V
    Q = np.linalg.solve(A, rhs)
    f[:, layout.POSITIONS] = Q
    f[:-1, layout.VELOCITIES] = Q[1:] - Q[:-1]
    return f.astype(np.asarray(features).dtype)


# ---------------------------------------------------------------------------------------------
# Time


def resample(positions: np.ndarray, src_fps: float, dst_fps: float = layout.FPS) -> np.ndarray:
    """Linear resampling by time (not by frame index) of [T, ...] samples."""
    positions = np.asarray(positions)
    T = positions.shape[0]
    if abs(src_fps - dst_fps) < 1e-6 or T < 2:
        return positions.copy()
    duration = (T - 1) / src_fps
    n = int(np.floor(duration * dst_fps + 1e-6)) + 1
    src_t = np.arange(n) * (src_fps / dst_fps)
    i0 = np.clip(np.floor(src_t).astype(int), 0, T - 1)
    i1 = np.clip(i0 + 1, 0, T - 1)
    w = (src_t - i0).reshape((-1,) + (1,) * (positions.ndim - 1))
    return positions[i0] * (1 - w) + positions[i1] * w


# ---------------------------------------------------------------------------------------------
# Normalisation


class Normalizer:
    """Per-dimension mean/std of the training features; travels with every checkpoint.
    Works on numpy arrays and torch tensors alike ([..., 262])."""

    MIN_STD = 1e-3

    def __init__(self, mean: np.ndarray, std: np.ndarray):
        self.mean = np.asarray(mean, dtype=np.float32)
        self.std = np.maximum(np.asarray(std, dtype=np.float32), self.MIN_STD)

    @classmethod
    def fit(cls, features: list[np.ndarray]) -> Normalizer:
        """Statistics over the frames of all clips, each counted with its mirror image."""
        stacked = np.concatenate([np.concatenate([f, mirror_features(f)]) for f in features]).astype(
            np.float64
        )
        return cls(stacked.mean(0), stacked.std(0))

    def _stats(self, like):
        if isinstance(like, np.ndarray):
            return self.mean, self.std
        import torch

        return (
            torch.as_tensor(self.mean, device=like.device, dtype=like.dtype),
            torch.as_tensor(self.std, device=like.device, dtype=like.dtype),
        )

    def normalize(self, x):
        mean, std = self._stats(x)
        return (x - mean) / std

    def denormalize(self, x):
        mean, std = self._stats(x)
        return x * std + mean
