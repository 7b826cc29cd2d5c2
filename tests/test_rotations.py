"""core.rotations without Blender: quaternions, continuous tracks, both Euler conventions, polar
decomposition; and the add-on's retargeting maths importing no bpy."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from core import rotations

ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")


def random_quaternions(n: int, seed: int = 0) -> np.ndarray:
    q = np.random.default_rng(seed).standard_normal((n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def test_quaternion_matrix_round_trip_and_sign():
    q = random_quaternions(200)
    R = rotations.quaternion_to_matrix(q)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    back = rotations.matrix_to_quaternion(R)
    assert np.all(back[:, 0] >= 0)
    np.testing.assert_allclose(back, q * np.sign(q[:, :1]), atol=1e-12)


def test_quaternion_matches_rodrigues():
    v = np.array([0.3, -1.1, 0.4])
    angle = np.linalg.norm(v)
    q = np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * v / angle])
    np.testing.assert_allclose(
        rotations.quaternion_to_matrix(q), rotations.axis_angle_to_matrix(v), atol=1e-12
    )


def test_continuous_quaternions_flip_to_one_hemisphere():
    q = random_quaternions(2)
    track = np.stack([q[0], -q[0], q[0], -q[0]])
    out = rotations.continuous_quaternions(track)
    np.testing.assert_allclose(out, np.broadcast_to(q[0], out.shape))


def test_resampling_slerps_the_short_way():
    q = np.array([[1.0, 0.0, 0.0, 0.0], [np.cos(0.5), np.sin(0.5), 0.0, 0.0]])
    mid = rotations.resample_quaternions(q, np.array([0.5]))[0]
    np.testing.assert_allclose(mid, [np.cos(0.25), np.sin(0.25), 0.0, 0.0], atol=1e-9)
    flipped = rotations.resample_quaternions(np.stack([q[0], -q[1]]), np.array([0.5]))[0]
    np.testing.assert_allclose(np.abs(flipped), np.abs(mid), atol=1e-9)


@pytest.mark.parametrize("order", ORDERS)
def test_bvh_euler_round_trip(order):
    rng = np.random.default_rng(1)
    angles = rng.uniform([-180, -89, -180], [180, 89, 180], (500, 3))
    R = rotations.euler_to_matrix(angles, order)
    np.testing.assert_allclose(rotations.matrix_to_euler(R, order), angles, atol=1e-8)
    # Gimbal lock: the angles are not unique but the rotation must come back.
    locked = np.array([[30.0, 90.0, 20.0], [-70.0, -90.0, 45.0]])
    R = rotations.euler_to_matrix(locked, order)
    np.testing.assert_allclose(
        rotations.euler_to_matrix(rotations.matrix_to_euler(R, order), order), R, atol=1e-9
    )


@pytest.mark.parametrize("order", ORDERS)
def test_blender_euler_is_the_bvh_order_reversed(order):
    """Blender's "XYZ" applies X first: the matrix BVH writes as "ZYX"."""
    q = random_quaternions(50, seed=3)
    euler = rotations.quaternion_to_euler(q, order)
    bvh_angles = euler[:, ["XYZ".index(a) for a in reversed(order)]]
    R = rotations.euler_to_matrix(bvh_angles, order[::-1], degrees=False)
    np.testing.assert_allclose(R, rotations.quaternion_to_matrix(q), atol=1e-10)


def test_blender_euler_track_stays_continuous():
    angles = np.linspace(0.0, 4 * np.pi, 200)  # two full turns about Z
    q = np.stack([np.cos(angles / 2), 0 * angles, 0 * angles, np.sin(angles / 2)], -1)
    euler = rotations.quaternion_to_euler(q, "XYZ")
    assert np.abs(np.diff(euler, axis=0)).max() < 0.1
    np.testing.assert_allclose(euler[:, 2], angles, atol=1e-6)


def test_axis_angle_form():
    q = random_quaternions(20, seed=5)
    out = rotations.quaternion_to_axis_angle(q)
    R = rotations.axis_angle_to_matrix(out[:, 1:] * out[:, :1])
    np.testing.assert_allclose(R, rotations.quaternion_to_matrix(q), atol=1e-10)
    assert np.all((out[:, 0] >= 0) & (out[:, 0] < 2 * np.pi))


def test_polar_rotation_splits_a_scaled_rotation():
    R = rotations.quaternion_to_matrix(random_quaternions(1, seed=9)[0])
    rot, scale = rotations.polar_rotation(2.5 * R)
    np.testing.assert_allclose(rot, R, atol=1e-12)
    assert scale == pytest.approx(2.5)


def test_component_stacks_agree_with_matrices():
    rng = np.random.default_rng(4)
    a, b, c = rng.uniform(-np.pi, np.pi, (3, 7))
    for order in ORDERS:
        axes = rotations.parse_order(order)
        stack = rotations.euler_components(a, b, c, axes)
        want = rotations.euler_to_matrix(np.stack([a, b, c], -1), order, degrees=False)
        np.testing.assert_allclose(np.moveaxis(stack, (0, 1), (-2, -1)), want, atol=1e-12)
        composed = rotations.compose_components(
            rotations.compose_components(
                rotations.axis_components(a, axes[0]), rotations.axis_components(b, axes[1])
            ),
            rotations.axis_components(c, axes[2]),
        )
        np.testing.assert_allclose(composed, stack, atol=1e-12)


def test_the_retargeting_maths_imports_no_bpy():
    """freemotion_blender.retarget (and its bone maps and rig rest data) in a Python where bpy
    cannot be imported; a solve on arrays runs there."""
    code = (
        "import sys; sys.modules['bpy'] = None\n"
        "import numpy as np\n"
        "from freemotion_blender import bone_maps, retarget, rig_rest\n"
        "assert 'bpy' not in [m for m in sys.modules if sys.modules[m] is not None]\n"
        "heads, tails, _ = rig_rest.rest_bones()\n"
        "print(len(bone_maps.PRESETS), heads.shape)\n"
    )
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split()[0] == str(len(__import__("core.rig_table").rig_table.RIGS))
