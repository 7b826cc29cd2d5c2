"""The 262-d representation: exact encode/decode, IK/FK, mirroring, canonical invariance."""

from __future__ import annotations

import numpy as np
import pytest

from core import layout, motion, skeleton
from core.rotations import axis_angle_to_matrix, matrix_to_6d, sixd_to_matrix, y_rotation


def random_motion(T=40, seed=0, scale=0.4):
    """A smooth random pose sequence from the canonical skeleton, standing on the floor."""
    rng = np.random.default_rng(seed)
    base = rng.normal(size=(22, 3)) * scale
    drift = rng.normal(size=(22, 3)) * 0.02
    rot = axis_angle_to_matrix(base[None] + drift[None] * np.arange(T)[:, None, None])
    root = np.stack([np.linspace(0, 1.5, T), np.full(T, 1.0), np.linspace(0, 0.5, T)], -1)
    pos = motion.forward_kinematics(rot, root)
    pos[..., 1] -= pos[..., 1].min()
    return pos


def test_sixd_round_trip_and_layout():
    R = axis_angle_to_matrix(np.random.default_rng(1).normal(size=(10, 3)))
    d = matrix_to_6d(R)
    assert (
        np.allclose(d[:, 0], R[:, 0, 0])
        and np.allclose(d[:, 1], R[:, 0, 1])
        and np.allclose(d[:, 4], R[:, 2, 0])
    )
    assert np.allclose(sixd_to_matrix(d), R)


def test_rest_pose_faces_plus_z_with_left_at_plus_x():
    rest = skeleton.rest_positions()
    assert rest[skeleton.JOINT_INDEX["left_hip"], 0] > 0 > rest[skeleton.JOINT_INDEX["right_hip"], 0]
    assert rest[skeleton.JOINT_INDEX["left_wrist"], 0] > 0.5
    assert np.allclose(motion.facing(rest), [0, 0, 1])
    assert rest[skeleton.JOINT_INDEX["left_foot"], 2] > 0  # toes point forward


def test_mirror_index_is_an_involution_and_offsets_are_symmetric():
    idx = np.array(skeleton.MIRROR_INDEX)
    assert np.all(idx[idx] == np.arange(22))
    mirrored = skeleton.REST_OFFSETS[idx] * [-1, 1, 1]
    assert np.allclose(mirrored, skeleton.REST_OFFSETS, atol=1e-6)


def test_encode_layout_and_exact_positions():
    pos = random_motion()
    feats, frame = motion.encode(pos)
    assert feats.shape == (pos.shape[0] - 1, layout.FEATURE_DIM)
    canon = frame.to_canonical(pos)
    assert np.allclose(motion.positions_from_features(feats), canon[:-1], atol=1e-5)
    assert np.allclose(feats[:, layout.VELOCITIES].reshape(-1, 22, 3), canon[1:] - canon[:-1], atol=1e-5)
    # Canonical frame: pelvis at (0, y, 0) on frame 0, facing +Z, feet on the floor.
    assert np.allclose(canon[0, 0, [0, 2]], 0, atol=1e-6)
    assert np.allclose(motion.facing(canon[0]), [0, 0, 1], atol=1e-6)
    assert abs(canon[..., 1].min()) < 1e-6
    assert np.allclose(frame.to_world(canon), pos)


def test_decoded_rotations_reproduce_positions_by_fk():
    pos = random_motion(seed=3)
    dec = motion.decode(motion.encode(pos)[0])
    fk = motion.forward_kinematics(dec.rotations, dec.positions[:, 0], dec.offsets)
    assert np.abs(fk - dec.positions).max() < 1e-6


def test_stored_rotations_are_the_ik_of_the_canonical_rest_pose():
    pos = random_motion(seed=5)
    feats, _ = motion.encode(pos)
    stored = motion.rotations_from_features(feats)
    ik = motion.inverse_kinematics(motion.positions_from_features(feats).astype(np.float64))
    assert np.allclose(stored[:, 1:], ik[:, 1:], atol=1e-4)


def test_mirroring_twice_is_identity_and_matches_mirrored_positions():
    pos = random_motion(seed=7)
    feats = motion.features_from_positions(pos)
    assert np.array_equal(motion.mirror_features(motion.mirror_features(feats)), feats)
    direct = motion.features_from_positions(motion.mirror_positions(pos))
    mirrored = motion.mirror_features(feats)
    assert np.allclose(direct[:, :132], mirrored[:, :132], atol=1e-5)
    assert np.array_equal(direct[:, layout.CONTACTS], mirrored[:, layout.CONTACTS])
    assert np.allclose(direct[:, layout.ROTATIONS], mirrored[:, layout.ROTATIONS], atol=1e-3)


@pytest.mark.parametrize("angle", [0.3, 2.0, -2.8])
def test_rigid_motion_of_the_world_leaves_canonical_features_unchanged(angle):
    pos = random_motion(seed=11)
    moved = pos @ y_rotation(angle).T + np.array([3.0, 0.7, -2.0])
    a, _ = motion.encode(pos)
    b, _ = motion.encode(moved)
    assert np.allclose(a, b, atol=1e-4)


def test_pair_is_expressed_in_the_reference_frame():
    a = random_motion(seed=1)
    b = random_motion(seed=2) @ y_rotation(np.pi).T + np.array([0.0, 0.0, 2.0])
    fa, fb, frame = motion.encode_pair(a, b)
    pa, pb = motion.positions_from_features(fa), motion.positions_from_features(fb)
    # Horizontal offsets between the two people are preserved by the shared frame.
    d_world = np.linalg.norm((a[:-1, 0] - b[:-1, 0])[:, [0, 2]], axis=-1)
    d_canon = np.linalg.norm((pa[:, 0] - pb[:, 0])[:, [0, 2]], axis=-1)
    assert np.allclose(d_world, d_canon, atol=1e-5)
    moved = [p @ y_rotation(1.1).T + [1, 0, 1] for p in (a, b)]
    fa2, fb2, _ = motion.encode_pair(*moved)
    assert np.allclose(fb, fb2, atol=1e-4)


def test_resample_is_by_time():
    x = np.arange(121, dtype=float)[:, None]  # 1 s at 120 fps
    y = motion.resample(x, 120, 30)
    assert y.shape[0] == 31 and np.allclose(y[:, 0], np.arange(31) * 4)
    z = motion.resample(np.arange(25, dtype=float)[:, None], 24, 30)
    assert z.shape[0] == 31 and np.isclose(z[-1, 0], 24)


def test_normalizer_round_trip_numpy_and_torch():
    torch = pytest.importorskip("torch")
    feats = [motion.features_from_positions(random_motion(seed=s)) for s in range(3)]
    norm = motion.Normalizer.fit(feats)
    x = feats[0]
    assert np.allclose(norm.denormalize(norm.normalize(x)), x, atol=1e-5)
    t = torch.as_tensor(x)
    assert torch.allclose(norm.denormalize(norm.normalize(t)), t, atol=1e-5)
    # Mirrored statistics: left/right pairs share their std.
    assert np.allclose(norm.std[3 * 1], norm.std[3 * 2])
