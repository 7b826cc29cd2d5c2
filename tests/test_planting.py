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
