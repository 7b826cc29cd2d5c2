"""Generated people keep the model's skeleton (core.proportions) and stand on the floor
(core.floor), without changing motion that already does."""

from __future__ import annotations

import numpy as np
from addon_motions import walk

from core import floor, integrity, layout, motion, proportions
from core.planting import LEGS
from core.skeleton import REST_OFFSETS


def _features(positions: np.ndarray) -> np.ndarray:
    f = motion.features_from_positions(np.concatenate([positions, positions[-1:]]))
    return f.astype(np.float64)


def _on(offsets: np.ndarray, frames: int = 90) -> np.ndarray:
    """The fixture walk's rotations on ``offsets``, its lowest joint on the floor."""
    m = walk(frames)
    p = motion.forward_kinematics(m.rotations, m.root_translation, offsets)
    p[..., 1] -= p[..., 1].min()
    return p


def test_a_person_of_the_model_skeleton_is_left_as_it_is():
    f = _features(_on(REST_OFFSETS))
    out = proportions.onto_skeleton(f)
    np.testing.assert_allclose(out[:, layout.POSITIONS], f[:, layout.POSITIONS], atol=2e-3)
    np.testing.assert_allclose(out[:, layout.ROTATIONS], f[:, layout.ROTATIONS], atol=2e-2)


def test_a_long_limbed_body_takes_the_skeleton_lengths_and_keeps_its_pelvis_path_and_feet():
    """As the network makes one for dance prompts: every bone 1.35× long, on the floor."""
    giant = _on(REST_OFFSETS * 1.35)
    assert integrity.bone_deviation(giant) > 0.03
    f = _features(giant)
    out = proportions.onto_skeleton(f)
    P = out[:, layout.POSITIONS].reshape(len(out), -1, 3)
    assert integrity.bone_deviation(P) < 1e-3
    np.testing.assert_allclose(P[:, 0, [0, 2]], giant[:, 0, [0, 2]], atol=1e-9)
    for _, _, ankle, _ in LEGS:  # the supporting foot is where it was
        low = giant[:, ankle, 1] < np.percentile(giant[:, ankle, 1], 30)
        assert np.abs(P[low, ankle] - giant[low, ankle]).max() < 0.03
    v = out[:-1, layout.VELOCITIES].reshape(len(out) - 1, -1, 3)
    np.testing.assert_allclose(v, np.diff(P, axis=0), atol=1e-9)


def test_the_frames_before_start_are_kept():
    f = _features(_on(REST_OFFSETS * 1.3))
    out = proportions.onto_skeleton(f, start=20)
    np.testing.assert_array_equal(out[:20, layout.POSITIONS], f[:20, layout.POSITIONS])
    assert integrity.bone_deviation(out[20:, layout.POSITIONS].reshape(-1, 22, 3)) < 1e-3


def test_a_hovering_stretch_comes_down_to_the_floor():
    m = walk(150)
    up = m.positions.copy()
    up[40:110, :, 1] += 0.12  # two seconds with both feet 12 cm up
    out = floor.grounded(up)
    assert integrity.floor_gap(out[50:100]) < 0.01
    np.testing.assert_allclose(out[:20], m.positions[:20] - [0, m.positions[:20, :, 1].min(), 0], atol=0.01)


def test_a_jump_keeps_its_flight():
    """A 0.5 s flight (a 30 cm jump) is not pulled down: only stretches longer than
    AIRBORNE_FRAMES are."""
    m = walk(120, speed=0.0)
    p = m.positions - [0, m.positions[..., 1].min(), 0]
    t = np.arange(15) / 30.0 - 7 / 30.0  # 15 frames in the air, the apex in the middle
    p[50:65, :, 1] += (0.3 * (1 - (t / (7.5 / 30.0)) ** 2))[:, None]
    out = floor.grounded(p)
    assert out[57, 0, 1] - np.median(out[:40, 0, 1]) > 0.25


def _contacts(frames: int, down: np.ndarray) -> np.ndarray:
    c = np.zeros((frames, 4))
    c[down, 0] = 1.0  # the left ankle down
    return c


def test_a_body_hovering_while_its_contacts_say_a_foot_is_down_stands_on_the_floor():
    """The model's dancers: 6 cm up on most frames, touching down once every half second, so
    the window's lowest height alone leaves them hovering; the contacts bring them down."""
    m = walk(150, speed=0.0)
    p = m.positions - [0, m.positions[..., 1].min(), 0]
    lift = np.where(np.arange(150) % 15 == 0, 0.0, 0.06)
    p[..., 1] += lift[:, None]
    assert integrity.floor_gap(floor.grounded(p)) > 0.04  # the contacts are needed
    out = floor.grounded(p, _contacts(150, np.arange(150)))
    assert integrity.floor_gap(out) <= floor.FOOT_LIFT + 0.005  # (the smoothing spreads touch-downs)
    assert out[..., 1].min() > -0.01  # and no one sinks through it


def test_contacts_leave_a_jump_between_them_in_the_air():
    m = walk(120, speed=0.0)
    p = m.positions - [0, m.positions[..., 1].min(), 0]
    t = np.arange(15) / 30.0 - 7 / 30.0
    p[50:65, :, 1] += (0.3 * (1 - (t / (7.5 / 30.0)) ** 2))[:, None]
    down = np.r_[0:50, 65:120]  # on the floor before take-off and after landing
    out = floor.grounded(p, _contacts(120, down))
    assert out[57, 0, 1] - np.median(out[:40, 0, 1]) > 0.25
    np.testing.assert_allclose(out[:40], p[:40], atol=0.01)  # a body on the floor is left there
