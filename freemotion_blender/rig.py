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

from . import body_mesh
from ._core import skeleton
from .rig_rest import TAIL_JOINT, rest_bones

PARENTS = skeleton.PARENTS
# One colour per character, in list order (the body's material and its viewport colour).
CHARACTER_COLORS = (
    (0.85, 0.35, 0.25),
    (0.25, 0.5, 0.85),
    (0.35, 0.7, 0.35),
    (0.85, 0.7, 0.2),
    (0.6, 0.4, 0.8),
    (0.3, 0.75, 0.75),
    (0.8, 0.45, 0.65),
    (0.55, 0.55, 0.3),
)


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


def add_body(armature, index: int = 0):
    """A mannequin mesh (body_mesh) skinned to ``armature``'s bones, in the character's colour,
    parented to the rig and linked where the rig is; returns the mesh object."""
    bones = list(armature.data.bones)
    names = [bone.name for bone in bones]
    heads = np.array([bone.head_local for bone in bones])
    tails = np.array([bone.tail_local for bone in bones])
    vertices, faces, owner = body_mesh.mannequin(names, heads, tails)
    name = f"{armature.name} body"
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(vertices.tolist(), [], faces)
    mesh.update()
    color = (*CHARACTER_COLORS[index % len(CHARACTER_COLORS)], 1.0)
    material = bpy.data.materials.new(name)
    material.diffuse_color = color  # Workbench and the viewport
    material.use_nodes = True
    principled = material.node_tree.nodes.get("Principled BSDF")
    if principled is not None:  # Eevee and Cycles
        principled.inputs["Base Color"].default_value = color
    mesh.materials.append(material)
    body = bpy.data.objects.new(name, mesh)
    body.color = color
    for j, bone_name in enumerate(names):
        group = body.vertex_groups.new(name=bone_name)
        group.add(np.flatnonzero(owner == j).tolist(), 1.0, "REPLACE")
    body.parent = armature
    body.modifiers.new("Armature", "ARMATURE").object = armature
    for collection in armature.users_collection:
        collection.objects.link(body)
    return body
