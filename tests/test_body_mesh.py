"""The mannequin's geometry (numpy): a capsule hugs its bone; every bone gets one."""

from __future__ import annotations

import numpy as np

from core import skeleton
from freemotion_blender import body_mesh, rig_rest


def test_a_capsule_hugs_its_bone():
    head, tail = np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.3, 1.0])
    vertices, faces = body_mesh.capsule(head, tail, 0.05)
    along = (vertices - head) @ np.array([0.0, 1.0, 0.0])
    off_axis = np.linalg.norm((vertices - head) - along[:, None] * np.array([0.0, 1.0, 0.0]), axis=-1)
    assert np.isclose(along.min(), -0.05) and np.isclose(along.max(), 0.35)
    assert off_axis.max() <= 0.05 + 1e-12 and np.isclose(off_axis.max(), 0.05)
    assert (
        all(max(f) < len(vertices) for f in faces) and len(faces) == 3 * body_mesh.SIDES + 2 * body_mesh.SIDES
    )


def test_every_bone_of_the_rig_gets_a_body_part_scaled_with_the_rig():
    heads, tails, _ = rig_rest.rest_bones()
    names = list(skeleton.JOINT_NAMES)
    vertices, faces, owner = body_mesh.mannequin(names, heads, tails)
    assert set(owner.tolist()) == set(range(len(names))) and len(owner) == len(vertices)
    small, _, _ = body_mesh.mannequin(names, heads * 0.5, tails * 0.5)
    assert np.allclose(small, vertices * 0.5)  # a half-size rig gets a half-size body
