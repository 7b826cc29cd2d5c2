"""The add-on's own 22-bone armature, built in Blender from the rest bones of :mod:`.rig_rest`.

Bones are named as core.skeleton.JOINT_NAMES; each has its head at its joint and its tail at its
child joint (the pelvis towards spine1, the chest towards the neck) or, for the leaves, along a
fixed rest direction (head up, hands along the forearm, toes forward). Rolls are chosen so that
every rest matrix is as plain as it can be: the bone's Z axis points forward (Blender -Y), except
on the feet and toes, which point forward themselves and take Z up. On vertical and horizontal
bones the rest matrix is then a signed permutation. The rig stands on z = 0, facing -Y.
"""

from __future__ import annotations

import bpy
import numpy as np

from ._core import skeleton
from .rig_rest import TAIL_JOINT, rest_bones

PARENTS = skeleton.PARENTS


def create_rig(name: str, offsets: np.ndarray = skeleton.REST_OFFSETS, collection=None):
    """A new armature object ``name`` (Blender may append .001) in the canonical rest pose.

    It is linked to ``collection`` (default: the active collection of the current context) and left
    in object mode; the previously active object and mode are restored.
    """
    heads, tails, z_hints = rest_bones(offsets)
    data = bpy.data.armatures.new(name)
    data.display_type = "OCTAHEDRAL"
    data["freemotion_rig"] = 1
    obj = bpy.data.objects.new(name, data)
    obj.show_in_front = True
    if collection is None:
        collection = bpy.context.collection or bpy.context.scene.collection
    collection.objects.link(obj)

    view_layer = bpy.context.view_layer
    previous = view_layer.objects.active
    previous_mode = previous.mode if previous is not None else "OBJECT"
    if previous_mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        bones = []
        for j, joint in enumerate(skeleton.JOINT_NAMES):
            bone = data.edit_bones.new(joint)
            bone.head = heads[j].tolist()
            bone.tail = tails[j].tolist()
            bone.align_roll(z_hints[j].tolist())
            if j:
                bone.parent = bones[PARENTS[j]]
                bone.use_connect = TAIL_JOINT.get(PARENTS[j]) == j
            bones.append(bone)
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    for pose_bone in obj.pose.bones:
        pose_bone.rotation_mode = "QUATERNION"
    if previous is not None and previous.name in view_layer.objects:
        view_layer.objects.active = previous
        if previous_mode != "OBJECT":
            bpy.ops.object.mode_set(mode=previous_mode)
    else:
        view_layer.objects.active = obj
    return obj
