"""The keyframe writer: new actions with fake-user safety, time resampling, rotation modes (its Euler
conversion against Blender's own mathutils; the rest of the rotation maths: test_rotations)."""

from __future__ import annotations

import numpy as np
import pytest
from addon_motions import walk

bpy = pytest.importorskip("bpy")
import mathutils  # noqa: E402

from core import rotations  # noqa: E402
from core.skeleton import JOINT_NAMES, model_to_blender  # noqa: E402
from freemotion_blender import bone_maps, keyframes, retarget, rig  # noqa: E402

pytestmark = [pytest.mark.bpy, pytest.mark.usefixtures("empty_scene")]


def keyed_rig(frames: int = 60, seed: int = 0):
    motion = walk(frames, seed=seed)
    obj = rig.create_rig("Keyed", motion.offsets)
    channels = retarget.solve(obj, motion, bone_maps.detect_bone_map(obj), plant_feet=False)
    return motion, obj, channels


def fcurves(action):
    return [
        fc
        for layer in action.layers
        for strip in layer.strips
        for bag in strip.channelbags
        for fc in bag.fcurves
    ]


def test_running_twice_makes_two_actions_and_keeps_the_first():
    _, obj, channels = keyed_rig(30)
    first = keyframes.write_action(obj, channels, "Ann", 1, 30)
    assert first.name == "FreeMotion Ann 1" and not first.use_fake_user
    second = keyframes.write_action(obj, channels, "Ann", 1, 30)
    assert second.name == "FreeMotion Ann 2"
    assert obj.animation_data.action == second
    assert first.use_fake_user and first.name in bpy.data.actions
    assert len(fcurves(first)) == len(fcurves(second)) > 22 * 4
    # The first take still plays when switched back to.
    obj.animation_data.action = first
    obj.animation_data.action_slot = first.slots[0]
    bpy.context.scene.frame_set(10)
    assert obj.pose.bones["left_knee"].rotation_quaternion[0] < 0.9999


def test_user_action_is_kept_with_a_fake_user():
    _, obj, channels = keyed_rig(20)
    obj.animation_data_create()
    mine = bpy.data.actions.new("my walk")
    obj.animation_data.action = mine
    obj.pose.bones["pelvis"].location = (0.0, 0.0, 0.0)
    obj.pose.bones["pelvis"].keyframe_insert("location", frame=1)
    action = keyframes.write_action(obj, channels, "Ann", 1, 30)
    assert mine.use_fake_user and mine.users >= 1
    assert action != mine and obj.animation_data.action == action


@pytest.mark.parametrize("scene_fps", [24, 25, 60])
def test_resampled_by_time_to_the_scene_rate(scene_fps):
    motion, obj, channels = keyed_rig(91)  # 3 s at 30 fps
    start = 11
    action = keyframes.write_action(obj, channels, "Rate", start, scene_fps)
    first, last = action.frame_range
    assert first == start
    assert (last - first) / scene_fps == pytest.approx(3.0, abs=1.0 / scene_fps)
    counts = {len(fc.keyframe_points) for fc in fcurves(action) if len(fc.keyframe_points) > 1}
    assert counts == {int(3 * scene_fps) + 1}
    # One second in, the rig is where the motion is at one second (frame 30 of the motion).
    bpy.context.scene.frame_set(start + scene_fps)
    world = np.array(obj.matrix_world)
    heads = np.array([obj.pose.bones[n].head for n in JOINT_NAMES]) @ world[:3, :3].T + world[:3, 3]
    np.testing.assert_allclose(heads, model_to_blender(motion.positions[30]), atol=0.01)


@pytest.mark.parametrize("order", keyframes.EULER_ORDERS)
def test_euler_conversion_matches_mathutils(order):
    rng = np.random.default_rng(7)
    q = rng.standard_normal((50, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    euler = rotations.quaternion_to_euler(q, order)
    for k in range(len(q)):
        got = mathutils.Euler(euler[k].tolist(), order).to_matrix()
        want = mathutils.Quaternion(q[k].tolist()).to_matrix()
        np.testing.assert_allclose(np.array(got), np.array(want), atol=1e-6)  # mathutils is float32


def test_bones_in_euler_and_axis_angle_modes_are_keyed_in_their_mode():
    motion, obj, channels = keyed_rig(30)
    obj.pose.bones["left_knee"].rotation_mode = "YZX"
    obj.pose.bones["left_elbow"].rotation_mode = "AXIS_ANGLE"
    action = keyframes.write_action(obj, channels, "Modes", 1, 30)
    paths = {fc.data_path for fc in fcurves(action)}
    assert 'pose.bones["left_knee"].rotation_euler' in paths
    assert 'pose.bones["left_elbow"].rotation_axis_angle' in paths
    heads = None
    bpy.context.scene.frame_set(16)
    world = np.array(obj.matrix_world)
    heads = np.array([obj.pose.bones[n].head for n in JOINT_NAMES]) @ world[:3, :3].T + world[:3, 3]
    np.testing.assert_allclose(heads, model_to_blender(motion.positions[15]), atol=0.01)


def test_failed_write_leaves_no_action():
    _, obj, channels = keyed_rig(10)
    before = set(bpy.data.actions.keys())
    channels.rotations["no such bone"] = channels.rotations["pelvis"]
    with pytest.raises(ValueError, match="no such bone"):
        keyframes.write_action(obj, channels, "Broken", 1, 30)
    assert set(bpy.data.actions.keys()) == before


def test_control_rig_switches_are_set_and_keyed():
    _, obj, channels = keyed_rig(10)
    obj.pose.bones["pelvis"]["IK_FK"] = 0.0
    channels.properties[("pelvis", "IK_FK")] = 1.0
    action = keyframes.write_action(obj, channels, "Switch", 1, 30)
    assert obj.pose.bones["pelvis"]["IK_FK"] == 1.0
    assert 'pose.bones["pelvis"]["IK_FK"]' in {fc.data_path for fc in fcurves(action)}
