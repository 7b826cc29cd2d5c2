"""Foot planting in core (core.planting): what the generator returns and what rigs are keyed with."""

from __future__ import annotations

import numpy as np
import pytest
from addon_motions import walk

from core import motion, planting
from core.skeleton import JOINT_INDEX

ANKLE = JOINT_INDEX["left_ankle"]


def test_a_foot_dragged_farther_than_a_leg_reaches_is_left_as_generated():
    """A contact flag left on while the body travels 3 m is wrong: holding the foot would stretch
    the leg; a short stance of the same motion is still held."""
    m = walk(120, speed=1.5)
    contacts = np.zeros((120, 4))
    contacts[:, 0] = 1.0  # "down" the whole clip, 6 m of travel
    planted = planting.plant_positions(m.positions, contacts)
    np.testing.assert_allclose(planted[:, ANKLE], m.positions[:, ANKLE])
    contacts[:, 0] = 0.0
    contacts[20:30, 0] = 1.0
    planted = planting.plant_positions(m.positions, contacts)

    def slide(p):
        return np.linalg.norm(np.diff(p[20:30, ANKLE, [0, 2]], axis=0), axis=-1).sum()

    assert slide(planted) < 0.3 * slide(m.positions)


@pytest.mark.slow
def test_generated_people_come_with_their_feet_planted():
    from core.generate import default_checkpoint, get_generator
    from core.scene import PersonSpec, SamplerSettings, SceneRequest

    if not default_checkpoint().exists():
        pytest.fail("the embedded default checkpoint is missing")
    request = SceneRequest([PersonSpec("a person walks forward", 120)], "", SamplerSettings(seed=0))
    (p,) = get_generator().generate(request)
    fk = motion.forward_kinematics(p.rotations, p.root_translation, p.offsets)
    assert np.abs(fk - p.positions).max() < 1e-9  # the contract holds after planting
    held = []
    for ankle, channel in ((JOINT_INDEX["left_ankle"], 0), (JOINT_INDEX["right_ankle"], 2)):
        for first, last in planting.contact_spans(p.contacts[:, channel] > planting.CONTACT_THRESHOLD):
            if last - first >= 3:
                held.append(
                    np.linalg.norm(np.diff(p.positions[first : last + 1, ankle, [0, 2]], axis=0), axis=-1)
                )
    assert held and np.median(np.concatenate(held)) * 30 <= 0.02  # median contact slide under 2 cm/s


TOE = JOINT_INDEX["left_foot"]
KNEE = JOINT_INDEX["left_knee"]
HIP = JOINT_INDEX["left_hip"]


def _ground_steps(p, joint, first, last):
    return np.linalg.norm(np.diff(p[first : last + 1, joint, [0, 2]], axis=0), axis=-1)


def test_a_heel_that_lifts_hands_the_hold_to_the_toe_without_a_jump():
    """Heel down on frames 20-27, then the toe alone on 28-33 (the heel lifting): the ankle is
    held first, then the toe, which stays where it was when the heel let go; bones keep their
    lengths. (The fixture's root moves regardless of its legs, so a long stance leaves a leg's
    reach: the walk is slow and the stance short.)"""
    m = walk(120, speed=0.5)
    contacts = np.zeros((120, 4))
    contacts[20:28, 0] = 1.0
    contacts[20:34, 1] = 1.0
    planted = planting.plant_positions(m.positions, contacts)
    assert _ground_steps(planted, ANKLE, 20, 27).sum() < 0.3 * _ground_steps(m.positions, ANKLE, 20, 27).sum()
    assert _ground_steps(planted, TOE, 28, 33).sum() < 0.4 * _ground_steps(m.positions, TOE, 28, 33).sum()
    # The hand-over: the toe moves no more from frame 27 to 28 than the generated toe did.
    assert _ground_steps(planted, TOE, 27, 28)[0] <= _ground_steps(m.positions, TOE, 27, 28)[0]
    for a, b in ((HIP, KNEE), (KNEE, ANKLE), (ANKLE, TOE)):
        np.testing.assert_allclose(
            np.linalg.norm(planted[:, a] - planted[:, b], axis=-1),
            np.linalg.norm(m.positions[:, a] - m.positions[:, b], axis=-1),
            atol=1e-9,
        )


def test_a_toe_held_alone_without_its_heel_is_still_held():
    """A stance the network marks with the toe channel alone (standing on tiptoe, or the heel not
    yet down) is held at the toe."""
    m = walk(120, speed=0.5)
    contacts = np.zeros((120, 4))
    contacts[40:46, 1] = 1.0
    planted = planting.plant_positions(m.positions, contacts)
    assert _ground_steps(planted, TOE, 40, 45).sum() < 0.4 * _ground_steps(m.positions, TOE, 40, 45).sum()


def test_a_foot_low_and_slow_counts_as_down_by_the_datas_own_rule():
    """contacts_with_kinematics: the network's channels, and on where a foot joint is low and
    slow as core.motion.foot_contacts labels the training clips; a raised or fast foot stays off."""
    F = 30
    positions = np.zeros((F, 22, 3))
    positions[:, :, 1] = 1.0  # every joint a metre up ...
    positions[:, JOINT_INDEX["left_ankle"], 1] = 0.08  # ... but the left ankle, low and still
    positions[:, JOINT_INDEX["right_foot"], 1] = 0.02  # the right toe low, but sliding 1.5 m/s
    positions[:, JOINT_INDEX["right_foot"], 0] = np.arange(F) * 0.05
    network = np.zeros((F, 4))
    network[5:9, 3] = 0.9  # the network says the right toe is down for a moment
    c = planting.contacts_with_kinematics(positions, network)
    assert c.shape == (F, 4)
    assert (c[:, 0] == 1).all()  # low and still: down
    assert (c[:, 1] == 0).all() and (c[:, 2] == 0).all()  # a metre up: not
    np.testing.assert_array_equal(c[:, 3] > 0.5, network[:, 3] > 0.5)  # fast: only the network's


def _slow_slides(positions: np.ndarray) -> float:
    """Share of frame transitions in which a toe on the floor (under 5 cm) slides at 0.5-0.95 m/s:
    skating by the evaluator's measure (core.eval.metrics.foot_skating_ratio) and a foot down by
    the data's contact rule. (A swing foot passing low at walking speed is the rest of that
    measure, in real clips as well.)"""
    toes = positions[:, [JOINT_INDEX["left_foot"], JOINT_INDEX["right_foot"]]]
    speed = np.linalg.norm(np.diff(toes[..., [0, 2]], axis=0), axis=-1) * 30
    low = (toes[:-1, :, 1] < 0.05) & (toes[1:, :, 1] < 0.05)
    return float((low & (speed > 0.5) & (speed < 0.95)).any(-1).mean())


@pytest.mark.slow
def test_generated_toes_do_not_slide_slowly_on_the_floor():
    """The default model's people, planted against as generated: the slow slides of toes on the
    floor, most of which the network's contact channels miss, are caught by the data's own contact
    rule and held; and planting moves no foot faster than a real one."""
    from core.generate import default_checkpoint, get_generator
    from core.scene import PersonSpec, SamplerSettings, SceneRequest

    if not default_checkpoint().exists():
        pytest.fail("the embedded default checkpoint is missing")
    prompts = ("a person turns around in place", "someone waves with the right hand", "a person walks slowly")
    slides = {}
    for plant in (False, True):
        slides[plant] = []
        for k, text in enumerate(prompts):
            settings = SamplerSettings(seed=k, steps=20, plant_feet=plant)
            (p,) = get_generator().generate(SceneRequest([PersonSpec(text, 120)], "", settings))
            slides[plant].append(_slow_slides(p.positions))
            feet = p.positions[:, [7, 8, 10, 11]]
            assert np.linalg.norm(np.diff(feet, axis=0), axis=-1).max() * 30 < 6.0  # m/s
    print(slides)
    assert np.mean(slides[True]) < 0.5 * np.mean(slides[False])
