"""Metrics on hand-built inputs whose values are known in closed form."""

from __future__ import annotations

import numpy as np
import pytest

from core.eval import metrics
from core.skeleton import FOOT_HEIGHT_THRESHOLDS, FOOT_JOINTS, rest_pelvis_height, rest_positions

# --- FID --------------------------------------------------------------------------------------------


def _random_cov(rng, d):
    a = rng.normal(size=(d, d))
    return a @ a.T + 0.1 * np.eye(d)


def test_fid_of_a_set_against_itself_is_zero():
    emb = np.random.default_rng(0).normal(size=(500, 16)) * 6.0
    assert metrics.fid(emb, emb) == pytest.approx(0.0, abs=1e-8)


def test_fid_self_is_zero_with_singular_covariance():
    # Fewer samples than dimensions (as with 512-d embeddings and small sets): rank-deficient covariances.
    emb = np.random.default_rng(1).normal(size=(40, 128)) * 6.0
    assert metrics.fid(emb, emb) == pytest.approx(0.0, abs=1e-8)
    other = np.random.default_rng(2).normal(size=(40, 128)) * 6.0
    value = metrics.fid(emb, other)
    assert np.isfinite(value) and value > 0
    assert value == pytest.approx(metrics.fid(other, emb), rel=1e-9)


def test_frechet_distance_diagonal_closed_form():
    mu1, mu2 = np.array([0.0, 1.0, 2.0]), np.array([1.0, -1.0, 2.5])
    v1, v2 = np.array([1.0, 4.0, 0.25]), np.array([9.0, 1.0, 0.25])
    expected = np.sum((mu1 - mu2) ** 2) + np.sum((np.sqrt(v1) - np.sqrt(v2)) ** 2)
    got = metrics.frechet_distance(mu1, np.diag(v1), mu2, np.diag(v2))
    assert got == pytest.approx(expected, rel=1e-12)


def test_frechet_distance_non_commuting_2x2_closed_form():
    # For 2x2: eig(S1 S2) = l1, l2 >= 0 and sqrt(l1) + sqrt(l2) = sqrt(tr(S1 S2) + 2 sqrt(det S1 det S2)).
    s1 = np.array([[2.0, 0.7], [0.7, 1.0]])
    s2 = np.array([[0.5, -0.3], [-0.3, 3.0]])
    assert not np.allclose(s1 @ s2, s2 @ s1)
    mu1, mu2 = np.array([0.3, -0.2]), np.array([-1.0, 0.5])
    tr_sqrt = np.sqrt(np.trace(s1 @ s2) + 2 * np.sqrt(np.linalg.det(s1) * np.linalg.det(s2)))
    expected = np.sum((mu1 - mu2) ** 2) + np.trace(s1) + np.trace(s2) - 2 * tr_sqrt
    assert metrics.frechet_distance(mu1, s1, mu2, s2) == pytest.approx(expected, rel=1e-12)
    assert metrics.frechet_distance(mu2, s2, mu1, s1) == pytest.approx(expected, rel=1e-12)


def test_frechet_distance_matches_the_eigenvalues_of_the_product():
    # Independent route: tr((S1 S2)^(1/2)) = sum of sqrt of the (real, >= 0) eigenvalues of S1 S2.
    rng = np.random.default_rng(16)
    s1, s2 = _random_cov(rng, 32), _random_cov(rng, 32)
    eig = np.linalg.eigvals(s1 @ s2)
    assert np.abs(eig.imag).max() < 1e-8 * np.abs(eig).max() and eig.real.min() > 0
    expected = np.trace(s1) + np.trace(s2) - 2 * np.sqrt(eig.real).sum()
    got = metrics.frechet_distance(np.zeros(32), s1, np.zeros(32), s2)
    assert got == pytest.approx(expected, rel=1e-9)


def test_fid_of_samples_approaches_the_gaussian_value():
    rng = np.random.default_rng(3)
    d = 4
    s1, s2 = _random_cov(rng, d), _random_cov(rng, d)
    mu1, mu2 = rng.normal(size=d), rng.normal(size=d)
    exact = metrics.frechet_distance(mu1, s1, mu2, s2)
    a = rng.multivariate_normal(mu1, s1, size=200_000)
    b = rng.multivariate_normal(mu2, s2, size=200_000)
    assert metrics.fid(a, b) == pytest.approx(exact, rel=0.02)


def test_gaussian_fit_matches_numpy_cov():
    emb = np.random.default_rng(4).normal(size=(50, 3))
    mu, sigma = metrics.gaussian_fit(emb)
    np.testing.assert_allclose(mu, emb.mean(0))
    np.testing.assert_allclose(sigma, np.cov(emb.T))


def test_frechet_distance_rejects_non_psd_input():
    bad = np.array([[1.0, 0.0], [0.0, -1.0]])
    with pytest.raises(ValueError, match="positive semi-definite"):
        metrics.frechet_distance(np.zeros(2), bad, np.zeros(2), np.eye(2))


# --- R-precision, MM-Dist ---------------------------------------------------------------------------


def test_r_precision_of_aligned_embeddings_is_one():
    motion = np.random.default_rng(5).normal(size=(96 * 3 + 10, 32))
    text = motion + 1e-3 * np.random.default_rng(6).normal(size=motion.shape)
    r = metrics.r_precision(text, motion)
    np.testing.assert_array_equal(r, [1.0, 1.0, 1.0])
    assert metrics.r_precision(text, motion, per_batch=True).shape == (3, 3)


def test_r_precision_of_shuffled_pairs_is_chance():
    rng = np.random.default_rng(7)
    n = 96 * 60
    motion = rng.normal(size=(n, 64))
    text = motion + 0.1 * rng.normal(size=motion.shape)
    r = metrics.r_precision(text, motion[rng.permutation(n)])
    # Chance is p = k / 96; allow 4 binomial standard errors over the 5760 rows.
    chance = np.arange(1, 4) / 96
    np.testing.assert_array_less(np.abs(r - chance), 4 * np.sqrt(chance * (1 - chance) / n))


def test_r_precision_counts_the_true_rank():
    # Every text sits at the origin and motion j at distance j + 0.5, so row i's true match has rank i.
    text = np.zeros((4, 4))
    motion = np.diag([0.5, 1.5, 2.5, 3.5])
    r = metrics.r_precision(text, motion, top_k=4, batch_size=4)
    np.testing.assert_allclose(r, [0.25, 0.5, 0.75, 1.0])


def test_r_precision_drops_the_incomplete_batch():
    rng = np.random.default_rng(8)
    motion = rng.normal(size=(96 + 50, 16))
    text = motion.copy()
    text[96:] = rng.normal(size=(50, 16))  # garbage in the dropped tail
    np.testing.assert_array_equal(metrics.r_precision(text, motion), [1.0, 1.0, 1.0])
    with pytest.raises(ValueError):
        metrics.r_precision(text[:95], motion[:95])


def test_mm_dist():
    motion = np.random.default_rng(9).normal(size=(200, 8))
    assert metrics.mm_dist(motion, motion) == 0.0
    offset = np.zeros(8)
    offset[3] = 0.7
    assert metrics.mm_dist(motion + offset, motion) == pytest.approx(0.7)


# --- diversity, multimodality, CI -------------------------------------------------------------------


def test_diversity_of_a_constant_set_is_zero():
    emb = np.tile(np.arange(5.0), (400, 1))
    assert metrics.diversity(emb, rng=0) == 0.0


def test_diversity_of_two_points_is_three_times_their_distance():
    # Both index draws are permutations of (0, 1): identical (value 0) or swapped (value 6 d / 2).
    emb = np.array([[0.0, 0.0], [3.0, 4.0]])
    seen = {metrics.diversity(emb, pairs=2, rng=seed) for seed in range(20)}
    assert seen == {0.0, 15.0}
    seen = {metrics.diversity(emb, pairs=2, rng=seed, emb_scale=1.0) for seed in range(20)}
    assert seen == {0.0, 2.5}


def test_diversity_uses_the_given_draw_order():
    emb = np.random.default_rng(10).normal(size=(400, 8))
    gen = np.random.default_rng(11)
    first, second = gen.choice(400, 300, replace=False), gen.choice(400, 300, replace=False)
    expected = np.linalg.norm(6 * emb[first] - 6 * emb[second], axis=1).mean() / 2
    assert metrics.diversity(emb, rng=np.random.default_rng(11)) == pytest.approx(expected)
    with pytest.raises(ValueError):
        metrics.diversity(emb[:299])


def test_multimodality():
    rng = np.random.default_rng(12)
    constant = np.repeat(rng.normal(size=(5, 1, 8)), 30, axis=1)
    assert metrics.multimodality(constant, rng=0) == 0.0
    emb = rng.normal(size=(5, 30, 8))
    gen = np.random.default_rng(13)
    first, second = gen.choice(30, 10, replace=False), gen.choice(30, 10, replace=False)
    expected = np.linalg.norm(emb[:, first] - emb[:, second], axis=2).mean()
    assert metrics.multimodality(emb, rng=13) == pytest.approx(expected)


def test_confidence_interval():
    assert metrics.confidence_interval([2.5] * 20) == (2.5, 0.0)
    mean, half = metrics.confidence_interval([1.0, 3.0])
    assert mean == 2.0 and half == pytest.approx(1.96 * 1.0 / np.sqrt(2))
    mean, half = metrics.confidence_interval(np.array([[1.0, 0.0], [3.0, 0.0]]))
    np.testing.assert_allclose(mean, [2.0, 0.0])
    np.testing.assert_allclose(half, [1.96 / np.sqrt(2), 0.0])


# --- physical metrics -------------------------------------------------------------------------------


def _standing(frames: int) -> np.ndarray:
    """The rest pose standing on the floor (lowest joint at y = 0), repeated over frames."""
    pose = rest_positions()
    pose[:, 1] += rest_pelvis_height()
    return np.repeat(pose[None], frames, axis=0)


def test_foot_skating_zero_when_standing_still():
    assert metrics.foot_skating_ratio(_standing(60)) == 0.0
    assert metrics.foot_skating_ratio(_standing(60), FOOT_HEIGHT_THRESHOLDS, joints=FOOT_JOINTS) == 0.0


def test_foot_skating_one_when_planted_feet_slide():
    pos = _standing(60)
    pos[..., 0] += 0.05 * np.arange(60)[:, None]  # 1.5 m/s sideways with the feet on the floor
    assert metrics.foot_skating_ratio(pos) == 1.0
    # The same slide 1 m above the floor is not skating, and walking speed below threshold is not either.
    lifted = pos.copy()
    lifted[..., 1] += 1.0
    assert metrics.foot_skating_ratio(lifted) == 0.0
    slow = _standing(60)
    slow[..., 0] += 0.01 * np.arange(60)[:, None]  # 0.3 m/s
    assert metrics.foot_skating_ratio(slow) == 0.0
    # The zero-padded 5-frame average at the ends is 3/5 of the speed: 0.18 m/s at the first transition.
    assert metrics.foot_skating_ratio(slow, vel_thresh=0.15) == 1.0
    assert metrics.foot_skating_ratio(slow, vel_thresh=0.2) == pytest.approx(57 / 59)


def test_foot_skating_counts_only_the_sliding_transitions():
    pos = _standing(61)
    step = np.zeros(61)
    step[31:] = 0.05  # still for 30 transitions, then sliding at 1.5 m/s for 30
    pos[..., 0] += np.cumsum(step)[:, None]
    batch = np.stack([pos, _standing(61)])
    np.testing.assert_allclose(metrics.foot_skating_ratio(batch), [0.5, 0.0])


def test_floating_and_ground_penetration():
    pos = _standing(10)
    assert metrics.floating_ratio(pos) == 0.0 and metrics.ground_penetration(pos) == 0.0
    pos[:4, :, 1] += 0.5  # 4 frames in the air
    pos[8:, :, 1] -= 0.2  # 2 frames sunk into the floor
    assert metrics.floating_ratio(pos) == pytest.approx(0.4)
    assert metrics.ground_penetration(pos) == pytest.approx(0.2)
    assert metrics.ground_penetration(pos, thresh=0.3) == 0.0


def _brute_segment_distance(p1, q1, p2, q2, n=801):
    s = np.linspace(0.0, 1.0, n)
    a = p1 + s[:, None] * (q1 - p1)
    b = p2 + s[:, None] * (q2 - p2)
    return np.linalg.norm(a[:, None] - b[None], axis=-1).min()


def test_segment_distance_against_brute_force_and_special_cases():
    rng = np.random.default_rng(14)
    pts = rng.normal(size=(40, 4, 3))
    got = metrics.segment_distance(pts[:, 0], pts[:, 1], pts[:, 2], pts[:, 3])
    want = [_brute_segment_distance(*p) for p in pts]
    np.testing.assert_allclose(got, want, atol=5e-3)
    assert np.all(got <= np.array(want) + 1e-12)
    o, x, y = np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
    z = np.array([0, 0, 1.0])
    assert metrics.segment_distance(-x, x, -y + z, y + z) == pytest.approx(1.0)  # crossing, 1 apart
    assert metrics.segment_distance(o, x, y, x + y) == pytest.approx(1.0)  # parallel
    assert metrics.segment_distance(o, x, 3 * x, 4 * x) == pytest.approx(2.0)  # collinear, apart
    assert metrics.segment_distance(o, o, y, y) == pytest.approx(1.0)  # two points
    assert metrics.segment_distance(o, 2 * x, x + y, x + y) == pytest.approx(1.0)  # point vs segment
    assert metrics.segment_distance(x + y, x + y, o, 2 * x) == pytest.approx(1.0)  # segment vs point


def test_interpenetration_of_identical_and_distant_bodies():
    body = _standing(20)
    assert metrics.interpenetration_ratio(body, body) == 1.0
    apart = body.copy()
    apart[..., 0] += 3.0
    assert metrics.interpenetration_ratio(body, apart) == 0.0
    mixed = np.where((np.arange(20) < 5)[:, None, None], body, apart)
    assert metrics.interpenetration_ratio(body, mixed) == pytest.approx(0.25)


def test_interpenetration_threshold_is_the_sum_of_radii():
    flat = _standing(2)
    flat[..., 2] = 0.0  # every bone in the plane z = 0, so a z shift d puts the bodies exactly d apart
    r = 0.1
    near, far = flat.copy(), flat.copy()
    near[..., 2] += 2 * r - 1e-3
    far[..., 2] += 2 * r + 1e-3
    np.testing.assert_allclose(metrics.capsule_gap(flat, far, radii=r), 1e-3, atol=1e-9)
    assert metrics.interpenetration_ratio(flat, near, radii=r) == 1.0
    assert metrics.interpenetration_ratio(flat, far, radii=r) == 0.0
    assert metrics.interpenetration_ratio(flat, near, radii=r, tolerance=0.01) == 0.0
    assert metrics.BONE_RADII.shape == (21,)


# --- control error ----------------------------------------------------------------------------------


def test_control_error_on_a_constructed_offset():
    rng = np.random.default_rng(15)
    pos = rng.normal(size=(2, 10, 22, 3))
    direction = np.array([0.6, 0.0, 0.8])
    offsets = np.full((2, 10), 0.1)
    offsets[0, 3] = 0.3  # beyond 0.2 only
    offsets[0, 4] = 0.7  # beyond both
    offsets[1, 9] = 5.0  # but not a controlled frame
    targets = pos[..., 0, :] + offsets[..., None] * direction
    mask = np.ones((2, 10), bool)
    mask[1, 9] = False
    err = metrics.control_error(pos, targets, mask)
    assert err.num_sequences == 2
    assert err.mean_error == pytest.approx(((0.8 + 0.3 + 0.7) / 10 + 0.1) / 2)
    assert err.max_error == pytest.approx(0.7)
    assert err.frame_fail == pytest.approx((0.2 / 2, 0.1 / 2))
    assert err.sequence_fail == pytest.approx((0.5, 0.5))
    assert err.as_dict()["sequence_fail@0.5"] == pytest.approx(0.5)


def test_control_error_of_another_joint_and_empty_masks():
    pos = np.zeros((3, 5, 22, 3))
    targets = np.zeros((3, 5, 3))
    targets[..., 1] = 0.25
    mask = np.zeros((3, 5), bool)
    mask[0, 2] = True  # only one controlled frame in one sequence; the others are left out
    err = metrics.control_error(pos, targets, mask, joint=15)
    assert err.num_sequences == 1 and err.mean_error == pytest.approx(0.25)
    assert err.frame_fail == (1.0, 0.0)
    with pytest.raises(ValueError):
        metrics.control_error(pos, targets, np.zeros((3, 5), bool))


def test_pelvis_path_error_ignores_height():
    pos = _standing(8)
    path = pos[:, 0, [0, 2]] + np.array([0.3, 0.4])
    pos[:, 0, 1] += 10.0  # height is irrelevant on the ground plane
    err = metrics.pelvis_path_error(pos, path)
    assert err.mean_error == pytest.approx(0.5)
    assert err.frame_fail == (1.0, 0.0) and err.sequence_fail == (1.0, 0.0)
