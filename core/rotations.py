"""Rotation maths in numpy, one home for the model, the BVH reader and the add-on's retargeting.

6D <-> matrix, shortest arcs, frames from two vectors, y-axis turns; quaternions (w, x, y, z) to
and from matrices, continuous tracks and their resampling, Blender's Euler and axis-angle forms;
Euler angles as BVH files hold them. Matrices act on column vectors (v' = R @ v). The 6D layout is
the reference's (§1.4): the first two columns of R flattened row by row, (R00, R01, R10, R11, R20,
R21). Two Euler conventions meet here and are named apart: BVH's order string lists the factors
left to right (``euler_to_matrix(..., "ZYX")`` is Rz @ Ry @ Rx), Blender's lists the axes in the
order they apply (``quaternion_to_euler(..., "XYZ")`` is the same Rz @ Ry @ Rx).
"""

from __future__ import annotations

import math

import numpy as np

EPS = 1e-9
_AXES = {"x": 0, "y": 1, "z": 2}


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


def polar_rotation(m: np.ndarray) -> tuple[np.ndarray, float]:
    """Rotation part and mean scale of a 3x3 matrix (polar decomposition)."""
    u, s, vt = np.linalg.svd(m)
    r = u @ vt
    if np.linalg.det(r) < 0:
        u[:, -1] *= -1
        r = u @ vt
    return r, float(np.mean(s))


# -- quaternions (w, x, y, z), as Blender stores them ------------------------------------------


def matrix_to_quaternion(m: np.ndarray) -> np.ndarray:
    """Rotation matrices [..., 3, 3] -> unit quaternions [..., 4] (w, x, y, z), w >= 0."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = np.moveaxis(
        np.asarray(m, dtype=np.float64), (-2, -1), (0, 1)
    )
    # Row k is 4 q_k (w, x, y, z); the row with the largest diagonal entry is best conditioned.
    rows = np.array(
        [
            [1 + m00 + m11 + m22, m21 - m12, m02 - m20, m10 - m01],
            [m21 - m12, 1 + m00 - m11 - m22, m01 + m10, m02 + m20],
            [m02 - m20, m01 + m10, 1 - m00 + m11 - m22, m12 + m21],
            [m10 - m01, m02 + m20, m12 + m21, 1 - m00 - m11 + m22],
        ]
    )
    best = np.argmax(np.stack([rows[k, k] for k in range(4)]), axis=0)
    q = np.moveaxis(np.take_along_axis(rows, best[None, None], axis=0)[0], 0, -1)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)


def continuous_quaternions(q: np.ndarray) -> np.ndarray:
    """Flip signs along the first axis so that consecutive quaternions are in the same hemisphere."""
    q = np.array(q, dtype=np.float64, copy=True)
    if q.shape[0] > 1:
        flips = np.where((q[1:] * q[:-1]).sum(-1) < 0, -1.0, 1.0)
        q[1:] *= np.cumprod(flips, axis=0)[..., None]
    return q


def resample_quaternions(q: np.ndarray, times: np.ndarray) -> np.ndarray:
    """[F, 4] quaternions at fractional frame positions (slerp on the continuous track)."""
    q = continuous_quaternions(q)
    i0 = np.clip(np.floor(times).astype(np.int64), 0, q.shape[0] - 1)
    i1 = np.minimum(i0 + 1, q.shape[0] - 1)
    w = (times - i0)[:, None]
    a, b = q[i0], q[i1]
    cos = np.clip((a * b).sum(-1, keepdims=True), -1.0, 1.0)
    theta = np.arccos(cos)
    sin = np.sin(theta)
    small = sin < 1e-6
    safe = np.where(small, 1.0, sin)
    wa = np.where(small, 1 - w, np.sin((1 - w) * theta) / safe)
    wb = np.where(small, w, np.sin(w * theta) / safe)
    out = wa * a + wb * b
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = np.moveaxis(np.asarray(q, dtype=np.float64), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def quaternion_to_euler(q: np.ndarray, order: str) -> np.ndarray:
    """[F, 4] quaternions -> [F, 3] Blender Euler angles (x, y, z) for Blender's ``order`` (``"XYZ"``
    applies X first), continuous along the track: 2 pi wraps and the equivalent (a + pi, pi - b, c + pi)
    solution are chosen to stay nearest the previous frame."""
    R = quaternion_to_matrix(q)
    i, j, k = ("XYZ".index(a) for a in order)
    sign = 1.0 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
    # R = R_k(c) R_j(b) R_i(a)
    b = np.arcsin(np.clip(-sign * R[:, k, i], -1.0, 1.0))
    a = np.arctan2(sign * R[:, k, j], R[:, k, k])
    c = np.arctan2(sign * R[:, j, i], R[:, i, i])
    # Pick, frame by frame, the solution (and 2 pi wraps) nearest the previous frame's angles
    # (plain floats: this loop is the writer's hot spot on Euler rigs).
    out = np.empty((len(a), 3))
    pa = pb = pc = 0.0
    two_pi = 2 * math.pi
    for t, (a0, b0, c0) in enumerate(zip(a.tolist(), b.tolist(), c.tolist())):
        best = None
        for x, y, z in ((a0, b0, c0), (a0 + math.pi, math.pi - b0, c0 + math.pi)):
            x += two_pi * round((pa - x) / two_pi)
            y += two_pi * round((pb - y) / two_pi)
            z += two_pi * round((pc - z) / two_pi)
            dist = abs(x - pa) + abs(y - pb) + abs(z - pc)
            if best is None or dist < best[0]:
                best = (dist, x, y, z)
        _, pa, pb, pc = best
        out[t] = pa, pb, pc
    # Back from (a about i, b about j, c about k) to Blender's (x, y, z) slots.
    euler = np.empty_like(out)
    euler[:, i], euler[:, j], euler[:, k] = out[:, 0], out[:, 1], out[:, 2]
    return euler


def quaternion_to_axis_angle(q: np.ndarray) -> np.ndarray:
    """[F, 4] -> [F, 4] Blender axis-angle (angle, x, y, z), angle in [0, 2 pi)."""
    q = continuous_quaternions(q)
    w = np.clip(q[:, 0], -1.0, 1.0)
    angle = 2 * np.arccos(w)
    s = np.sqrt(np.maximum(1 - w * w, 0.0))
    axis = np.where(s[:, None] > 1e-8, q[:, 1:] / np.maximum(s, 1e-12)[:, None], [0.0, 1.0, 0.0])
    return np.concatenate([angle[:, None], axis], -1)


# -- matrix stacks in component-major layout [3, 3, ...] (fast per-joint products) -------------


def compose_components(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Matrix product of component-major stacks [3, 3, ...] @ [3, 3, ...]."""
    out = np.empty(np.broadcast_shapes(A.shape, B.shape))
    for a in range(3):
        for c in range(3):
            out[a, c] = A[a, 0] * B[0, c] + A[a, 1] * B[1, c] + A[a, 2] * B[2, c]
    return out


def axis_components(angle: np.ndarray, axis: int) -> np.ndarray:
    """Rotation by ``angle`` [...] (radians) about one axis, as components [3, 3, ...]."""
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros((3, 3) + np.shape(angle))
    i, k = (axis + 1) % 3, (axis + 2) % 3
    out[axis, axis] = 1.0
    out[i, i] = c
    out[k, k] = c
    out[i, k] = -s
    out[k, i] = s
    return out


def euler_components(a: np.ndarray, b: np.ndarray, c: np.ndarray, axes: tuple[int, ...]) -> np.ndarray:
    """R_axes[0](a) @ R_axes[1](b) @ R_axes[2](c) in closed form, as components [3, 3, ...].

    The XYZ matrix, with the axes relabelled: for an order (i, j, k), R = P M P^T with P sending
    x, y, z to i, j, k; an odd permutation is a reflection, which negates the angles.
    """
    i, j, k = axes
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    ca, sa = np.cos(a), sign * np.sin(a)
    cb, sb = np.cos(b), sign * np.sin(b)
    cc, sc = np.cos(c), sign * np.sin(c)
    m = (
        (cb * cc, -cb * sc, sb),
        (ca * sc + sa * sb * cc, ca * cc - sa * sb * sc, -sa * cb),
        (sa * sc - ca * sb * cc, sa * cc + ca * sb * sc, ca * cb),
    )
    out = np.empty((3, 3) + np.shape(a))
    for r in range(3):
        for q in range(3):
            out[axes[r], axes[q]] = m[r][q]
    return out


# -- Euler angles, BVH convention (intrinsic: "ZXY" is R = Rz @ Rx @ Ry) ---------------------


def parse_order(order: str) -> tuple[int, int, int]:
    axes = tuple(_AXES.get(ch, -1) for ch in order.lower())
    if len(axes) != 3 or sorted(axes) != [0, 1, 2]:
        raise ValueError(f"rotation order must be a permutation of XYZ, not {order!r}")
    return axes  # type: ignore[return-value]


def euler_to_matrix(angles: np.ndarray, order: str = "ZXY", degrees: bool = True) -> np.ndarray:
    """Matrices [..., 3, 3] from Euler angles [..., 3] applied intrinsically in ``order``.

    ``angles[..., 0]`` is the angle about ``order[0]``: R = R_order[0] @ R_order[1] @ R_order[2].
    """
    angles = np.asarray(angles, dtype=np.float64)
    if degrees:
        angles = np.deg2rad(angles)
    out = None
    for k, axis in enumerate(parse_order(order)):
        factor = np.moveaxis(axis_components(angles[..., k], axis), (0, 1), (-2, -1))
        out = factor if out is None else out @ factor
    return out


def matrix_to_euler(matrices: np.ndarray, order: str = "ZXY", degrees: bool = True) -> np.ndarray:
    """Euler angles [..., 3] (inverse of :func:`euler_to_matrix`), middle angle in [-90, 90].

    At gimbal lock (middle angle at +-90 degrees) the last angle is set to 0.
    """
    R = np.asarray(matrices, dtype=np.float64)
    i, j, k = parse_order(order)
    # s = +1 for cyclic orders (XYZ, YZX, ZXY), -1 for the others.
    s = 1.0 if (j - i) % 3 == 1 else -1.0
    sin_b = np.clip(s * R[..., i, k], -1.0, 1.0)
    b = np.arcsin(sin_b)
    a = np.arctan2(-s * R[..., j, k], R[..., k, k])
    c = np.arctan2(-s * R[..., i, j], R[..., i, i])
    locked = np.abs(sin_b) > 1.0 - 1e-12
    if np.any(locked):
        a = np.where(locked, np.arctan2(s * R[..., k, j], R[..., j, j]), a)
        c = np.where(locked, 0.0, c)
    out = np.stack([a, b, c], axis=-1)
    return np.rad2deg(out) if degrees else out
