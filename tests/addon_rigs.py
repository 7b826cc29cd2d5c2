"""The rigs the real-bpy tests key onto, each made as a user gets it: the add-on's own rig, a
generated Rigify rig, a Mixamo-style rig as Blender's FBX importer leaves one (centimetres, Y up
inside an object turned 90 degrees and scaled 0.01, standing on its origin), and rigs Blender's
BVH importer makes from a Bandai-Namco and a CMU skeleton."""

from __future__ import annotations

import math
from pathlib import Path

import addon_utils
import bpy
from addon_motions import write_bandai_bvh, write_cmu_bvh

from freemotion_blender import rig

# Mixamo-style rest joints (a 1.75 m character in a T-pose, metres, Blender axes: facing -Y),
# left side only; the right side mirrors x. Its toe joints sit 2 cm above the soles.
MIXAMO_CENTRE = (
    ("Hips", None, (0.0, 0.0, 0.98)),
    ("Spine", "Hips", (0.0, 0.01, 1.08)),
    ("Spine1", "Spine", (0.0, 0.01, 1.20)),
    ("Spine2", "Spine1", (0.0, 0.01, 1.34)),
    ("Neck", "Spine2", (0.0, 0.0, 1.50)),
    ("Head", "Neck", (0.0, -0.01, 1.60)),
    ("HeadTop_End", "Head", (0.0, -0.01, 1.78)),
)
MIXAMO_LEFT = (
    ("LeftShoulder", "Spine2", (0.06, 0.0, 1.44)),
    ("LeftArm", "LeftShoulder", (0.18, 0.0, 1.44)),
    ("LeftForeArm", "LeftArm", (0.45, 0.0, 1.44)),
    ("LeftHand", "LeftForeArm", (0.71, 0.0, 1.44)),
    ("LeftUpLeg", "Hips", (0.09, 0.0, 0.93)),
    ("LeftLeg", "LeftUpLeg", (0.09, 0.0, 0.51)),
    ("LeftFoot", "LeftLeg", (0.09, 0.03, 0.09)),
    ("LeftToeBase", "LeftFoot", (0.09, -0.10, 0.02)),
    ("LeftToe_End", "LeftToeBase", (0.09, -0.18, 0.02)),
)
MIXAMO_TAILS = {
    "HeadTop_End": (0.0, 0.0, 0.08),
    "LeftHand": (0.09, 0.0, 0.0),
    "LeftToe_End": (0.0, -0.03, 0.0),
}


def mixamo_rig(prefix: str = "mixamorig:"):
    """A Mixamo-style armature as FBX import leaves it; bones point at their first child."""
    right = tuple(
        (n.replace("Left", "Right"), p.replace("Left", "Right"), (-x, y, z))
        for n, p, (x, y, z) in MIXAMO_LEFT
    )
    joints = {n: (p, xyz) for n, p, xyz in (*MIXAMO_CENTRE, *MIXAMO_LEFT, *right)}
    tails = dict(MIXAMO_TAILS)
    tails.update(
        {n.replace("Left", "Right"): (-x, y, z) for n, (x, y, z) in MIXAMO_TAILS.items() if "Left" in n}
    )
    first_child = {}
    for n, (p, _) in joints.items():
        first_child.setdefault(p, n)
    first_child["Spine2"] = "Neck"

    def local(xyz):  # world metres -> armature space: centimetres, Y up, facing +Z
        x, y, z = xyz
        return (100 * x, 100 * z, -100 * y)

    data = bpy.data.armatures.new("Mixamo")
    obj = bpy.data.objects.new("Mixamo", data)
    bpy.context.scene.collection.objects.link(obj)
    obj.rotation_euler = (math.pi / 2, 0.0, 0.0)
    obj.scale = (0.01, 0.01, 0.01)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    bones = {}
    for name, (parent, xyz) in joints.items():
        bone = data.edit_bones.new(prefix + name)
        bone.head = local(xyz)
        if name in first_child:
            bone.tail = local(joints[first_child[name]][1])
        else:
            bone.tail = local(tuple(a + b for a, b in zip(xyz, tails[name], strict=True)))
        if parent is not None:
            bone.parent = bones[parent]
        bones[name] = bone
    bpy.ops.object.mode_set(mode="OBJECT")
    bpy.context.view_layer.update()
    return obj


def rigify_rig():
    addon_utils.enable("rigify", default_set=True)
    bpy.ops.object.armature_human_metarig_add()
    bpy.ops.pose.rigify_generate()
    return bpy.context.object


def bvh_rig(path: Path, scale: float):
    addon_utils.enable("io_anim_bvh", default_set=True)
    assert bpy.ops.import_anim.bvh(filepath=str(path), global_scale=scale) == {"FINISHED"}
    return bpy.context.object


def make_rig(kind: str, tmp_path: Path, offsets):
    """One of "own", "rigify", "mixamo", "bandai", "cmu" in the current (empty) scene."""
    if kind == "own":
        return rig.create_rig("Own", offsets)
    if kind == "rigify":
        return rigify_rig()
    if kind == "mixamo":
        return mixamo_rig()
    if kind == "bandai":
        return bvh_rig(write_bandai_bvh(tmp_path / "bandai.bvh"), 0.01)
    if kind == "cmu":
        return bvh_rig(write_cmu_bvh(tmp_path / "cmu.bvh"), 0.056)
    raise ValueError(kind)
