"""The add-on's own rig at rest, as arrays (numpy, no bpy): the retargeter reads its leaf directions
and :mod:`.rig` builds the armature from it.

Each bone has its head at its joint and its tail at its child joint (the pelvis towards spine1, the
chest towards the neck) or, for the leaves, along a fixed rest direction (head up, hands along the
forearm, toes forward), with a Z-axis hint for its roll. The rig stands on z = 0, facing -Y.
"""

from __future__ import annotations

import numpy as np

from ._core import skeleton

NUM_JOINTS = skeleton.NUM_JOINTS
PARENTS = skeleton.PARENTS
JOINT_INDEX = skeleton.JOINT_INDEX

# The child joint a bone points at; the branch joints point along the body's axis.
TAIL_JOINT = {j: skeleton.CHILDREN[j][0] for j in range(NUM_JOINTS) if len(skeleton.CHILDREN[j]) == 1}
TAIL_JOINT[JOINT_INDEX["pelvis"]] = JOINT_INDEX["spine1"]
TAIL_JOINT[JOINT_INDEX["spine3"]] = JOINT_INDEX["neck"]

# Leaf bones (no child joint): rest direction in model space and length as a share of body height.
LEAF_DIRECTIONS = {
    JOINT_INDEX["head"]: (0.0, 1.0, 0.0),
    JOINT_INDEX["left_wrist"]: (1.0, 0.0, 0.0),
    JOINT_INDEX["right_wrist"]: (-1.0, 0.0, 0.0),
    JOINT_INDEX["left_foot"]: (0.0, 0.0, 1.0),
    JOINT_INDEX["right_foot"]: (0.0, 0.0, 1.0),
}
LEAF_LENGTHS = {"head": 0.12, "left_wrist": 0.06, "right_wrist": 0.06, "left_foot": 0.03, "right_foot": 0.03}

FORWARD_ROLL_EXCEPTIONS = {JOINT_INDEX[n] for n in ("left_ankle", "right_ankle", "left_foot", "right_foot")}
MODEL_FORWARD = np.array([0.0, 0.0, 1.0])
MODEL_UP = np.array([0.0, 1.0, 0.0])


def rest_bones(offsets: np.ndarray = skeleton.REST_OFFSETS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Heads [22, 3], tails [22, 3] and Z-axis hints [22, 3] of the rig in Blender space, feet on z = 0."""
    offsets = np.asarray(offsets, dtype=np.float64)
    joints = skeleton.rest_positions(offsets)
    joints[:, 1] += skeleton.rest_pelvis_height(offsets)
    height = float(joints[:, 1].max() - joints[:, 1].min())
    tails = np.empty_like(joints)
    z_hints = np.empty_like(joints)
    for j in range(NUM_JOINTS):
        if j in TAIL_JOINT:
            tails[j] = joints[TAIL_JOINT[j]]
        else:
            length = LEAF_LENGTHS[skeleton.JOINT_NAMES[j]] * max(height, 0.1)
            tails[j] = joints[j] + length * np.asarray(LEAF_DIRECTIONS[j])
        z_hints[j] = MODEL_UP if j in FORWARD_ROLL_EXCEPTIONS else MODEL_FORWARD
    return (
        skeleton.model_to_blender(joints),
        skeleton.model_to_blender(tails),
        skeleton.model_to_blender(z_hints),
    )
