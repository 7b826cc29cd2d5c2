"""Rotation helpers in numpy: 6D <-> matrix, shortest arcs, frames from two vectors, y-axis turns.

Matrices act on column vectors (v' = R @ v). The 6D layout is the reference's (§1.4): the first two
columns of R flattened row by row, (R00, R01, R10, R11, R20, R21).
"""

from __future__ import annotations

import numpy as np

EPS = 1e-9


def normalize(v: np.ndarray, axis: int = -1) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=axis, keepdims=True), EPS)


def matrix_to_6d(R: np.ndarray) -> np.ndarray:
    """[..., 3, 3] -> [..., 6] in the (R00, R01, R10, R11, R20, R21) layout."""
    return R[..., :, :2].reshape(R.shape[:-2] + (6,))


def sixd_to_matrix(d: np.ndarray) -> np.ndarray:
    """[..., 6] -> [..., 3, 3] by Gram-Schmidt on the two stored columns."""
    d = np.asarray(d, dtype=np.float64)
    c0 = normalize(d[..., 0::2])
    c1 = d[..., 1::2]
    c1 = normalize(c1 - (c0 * c1).sum(-1, keepdims=True) * c0)
    c2 = np.cross(c0, c1)
    return np.stack([c0, c1, c2], axis=-1)


def shortest_arc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation matrices [..., 3, 3] taking direction a onto direction b by the smallest angle."""
    a = normalize(np.asarray(a, dtype=np.float64))
    b = normalize(np.asarray(b, dtype=np.float64))
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=-1)
    c = (a * b).sum(-1)
    # Opposite vectors: any perpendicular axis works; pick one that is not parallel to a.
    fallback = np.cross(a, np.where(np.abs(a[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]))
    axis = np.where((s < 1e-8)[..., None], normalize(fallback), axis / np.maximum(s, EPS)[..., None])
    angle = np.arctan2(s, c)
    return axis_angle_to_matrix(axis * angle[..., None])


def axis_angle_to_matrix(v: np.ndarray) -> np.ndarray:
    """Rodrigues: rotation vectors [..., 3] -> matrices [..., 3, 3]."""
    v = np.asarray(v, dtype=np.float64)
    theta = np.linalg.norm(v, axis=-1)
    k = v / np.maximum(theta, EPS)[..., None]
    K = np.zeros(v.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2] = -k[..., 2], k[..., 1]
    K[..., 1, 0], K[..., 1, 2] = k[..., 2], -k[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -k[..., 1], k[..., 0]
    s = np.sin(theta)[..., None, None]
    c = np.cos(theta)[..., None, None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def frame_from_vectors(primary: np.ndarray, secondary: np.ndarray) -> np.ndarray:
    """Orthonormal frame [..., 3, 3] whose first column is ``primary`` and second lies in its plane
    with ``secondary`` (Gram-Schmidt); columns are (primary, secondary', primary x secondary')."""
    c0 = normalize(primary)
    c1 = normalize(secondary - (c0 * secondary).sum(-1, keepdims=True) * c0)
    return np.stack([c0, c1, np.cross(c0, c1)], axis=-1)


def y_rotation(angle: np.ndarray | float) -> np.ndarray:
    """Rotation about +Y by ``angle`` radians (+Z turns towards +X)."""
    angle = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros(angle.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 2] = c, s
    R[..., 1, 1] = 1.0
    R[..., 2, 0], R[..., 2, 2] = -s, c
    return R


def heading_of(forward: np.ndarray) -> np.ndarray:
    """Heading angle about +Y of ground directions [..., 3]: 0 for +Z, pi/2 for +X."""
    return np.arctan2(forward[..., 0], forward[..., 2])
