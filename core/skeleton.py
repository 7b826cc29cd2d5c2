"""The canonical 22-joint body every source skeleton is mapped onto (SMPL's first 22 joints).

Model space: Y up, metres, 30 frames per second, a person in rest pose faces +Z with the left
side at +X. Blender space is Z up; the map is Blender (x, y, z) = model (x, -z, y).

The rest pose is a T-pose. Bone lengths are the medians measured on the mapped Bandai-Namco
skeleton (``python -m core.tools.data measure-skeleton`` prints them); directions are the ideal
T-pose except the branch bones (hips, collars, toes), whose directions are measured too.
"""

from __future__ import annotations

import numpy as np

JOINT_NAMES = (
    "pelvis",
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
)
NUM_JOINTS = len(JOINT_NAMES)
JOINT_INDEX = {name: i for i, name in enumerate(JOINT_NAMES)}

PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)

# The kinematic chains of the reference (§1.2); the bone-length loss walks them.
KINEMATIC_CHAINS = (
    (0, 2, 5, 8, 11),
    (0, 1, 4, 7, 10),
    (0, 3, 6, 9, 12, 15),
    (9, 14, 17, 19, 21),
    (9, 13, 16, 18, 20),
)
BONES = tuple((p, c) for chain in KINEMATIC_CHAINS for p, c in zip(chain[:-1], chain[1:]))

LEFT_CHAIN = (1, 4, 7, 10, 13, 16, 18, 20)
RIGHT_CHAIN = (2, 5, 8, 11, 14, 17, 19, 21)
_SWAP = {**dict(zip(LEFT_CHAIN, RIGHT_CHAIN)), **dict(zip(RIGHT_CHAIN, LEFT_CHAIN))}
MIRROR_INDEX = tuple(_SWAP.get(j, j) for j in range(NUM_JOINTS))

# Feet as the representation orders its contact channels: left ankle, left toe, right ankle, right toe.
FOOT_JOINTS = (7, 10, 8, 11)
FOOT_HEIGHT_THRESHOLDS = (0.12, 0.05, 0.12, 0.05)
FOOT_VELOCITY_THRESHOLD = 0.001  # squared metres per frame
HEAD = 15
PELVIS = 0

# Joints that have more than one child get their rotation from a frame spanned by two child
# directions; all other rotations are the shortest arc from the rest bone to the posed bone.
CHILDREN = tuple(tuple(c for c, p in enumerate(PARENTS) if p == j) for j in range(NUM_JOINTS))

# Rest offsets (child position minus parent position) in metres, model space, T-pose.
# Measured on Bandai-Namco datasets 1+2 (``python -m core.tools.data measure-skeleton``, 213 clips).
REST_OFFSETS = np.array(
    [
        [0.0000, 0.0000, 0.0000],  # pelvis
        [0.0647, -0.0644, -0.0000],  # left_hip
        [-0.0647, -0.0644, -0.0000],  # right_hip
        [0.0000, 0.0787, 0.0000],  # spine1
        [0.0000, -0.3908, 0.0000],  # left_knee
        [0.0000, -0.3908, 0.0000],  # right_knee
        [0.0000, 0.0991, 0.0000],  # spine2
        [0.0000, -0.4099, 0.0000],  # left_ankle
        [0.0000, -0.4099, 0.0000],  # right_ankle
        [0.0000, 0.0270, 0.0000],  # spine3
        [0.0000, -0.0493, 0.1067],  # left_foot
        [0.0000, -0.0493, 0.1067],  # right_foot
        [0.0000, 0.1638, 0.0000],  # neck
        [0.0498, 0.1299, -0.0024],  # left_collar
        [-0.0498, 0.1299, -0.0024],  # right_collar
        [0.0000, 0.0646, 0.0000],  # head
        [0.0535, 0.0000, 0.0000],  # left_shoulder
        [-0.0535, 0.0000, 0.0000],  # right_shoulder
        [0.2433, 0.0000, 0.0000],  # left_elbow
        [-0.2433, 0.0000, 0.0000],  # right_elbow
        [0.2229, 0.0000, 0.0000],  # left_wrist
        [-0.2229, 0.0000, 0.0000],  # right_wrist
    ],
    dtype=np.float64,
)


def rest_positions(offsets: np.ndarray = REST_OFFSETS) -> np.ndarray:
    """Global joint positions [22, 3] of the rest pose with the pelvis at the origin."""
    out = np.zeros((NUM_JOINTS, 3))
    for j in range(1, NUM_JOINTS):
        out[j] = out[PARENTS[j]] + offsets[j]
    return out


def rest_pelvis_height(offsets: np.ndarray = REST_OFFSETS) -> float:
    """Height of the pelvis above the lowest joint when standing in the rest pose."""
    return float(-rest_positions(offsets)[:, 1].min())


# Axis conventions: one place for the model <-> Blender map.
MODEL_TO_BLENDER = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def model_to_blender(points: np.ndarray) -> np.ndarray:
    """Blender (x, y, z) = model (x, -z, y) for points or vectors [..., 3]."""
    return np.asarray(points) @ MODEL_TO_BLENDER.T


def blender_to_model(points: np.ndarray) -> np.ndarray:
    """Inverse of :func:`model_to_blender`."""
    return np.asarray(points) @ MODEL_TO_BLENDER
