"""The panel's data and operators in the installed extension: properties, the character list,
and Generate's validation (each bad input: a clear message, nothing changed in the file)."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest
from addon_harness import REPO, bpy_env, run_bpy

pytestmark = pytest.mark.bpy


PROPERTIES = """
install(ZIP)
properties = sys.modules[EXTENSION_MODULE + ".properties"]
preferences = sys.modules[EXTENSION_MODULE + ".preferences"]
groups = [*properties.classes, preferences.FREEMOTION_AP_preferences]
undocumented = []
for group in groups:
    for prop in group.bl_rna.properties:
        if prop.identifier in {"rna_type", "bl_idname"}:
            continue
        if not prop.name or not prop.description:
            undocumented.append(f"{group.__name__}.{prop.identifier}")
RESULT["undocumented"] = undocumented
RESULT["checked"] = [f"{g.__name__}.{p.identifier}" for g in groups for p in g.bl_rna.properties]
props = properties.FREEMOTION_PG_character.bl_rna.properties
RESULT["seconds_range"] = [props["seconds"].soft_min, props["seconds"].soft_max]
RESULT["target_type"] = props["target"].fixed_type.identifier
c = bpy.context.scene.freemotion.characters.add()
c.seconds = 60.0
RESULT["typed"] = c.seconds
c.seconds = 0.1
RESULT["typed_low"] = c.seconds
sampler = properties.FREEMOTION_PG_sampler.bl_rna.properties
RESULT["steps_range"] = [sampler["steps"].hard_min, sampler["steps"].hard_max]
"""


def test_every_property_has_a_name_a_description_and_a_range(extension_zip, tmp_path):
    result = run_bpy(f"ZIP = {str(extension_zip)!r}\n" + PROPERTIES, tmp_path)
    assert len(result["checked"]) >= 20 and result["undocumented"] == []
    assert result["seconds_range"] == [1.0, 10.0]  # the slider; typed values outside are refused, not clamped
    # Kept as typed (Generate refuses them with the range; test_addon_e2e), never silently changed.
    assert result["typed"] == 60.0 and abs(result["typed_low"] - 0.1) < 1e-6
    assert result["target_type"] == "Object"
    assert result["steps_range"] == [1, 1000]


LIST_OPERATORS = """
install(ZIP)
prefs = bpy.context.preferences.addons[EXTENSION_MODULE].preferences
prefs.default_steps = 7
prefs.default_guidance_scale = 2.5
fm = bpy.context.scene.freemotion
names = lambda: [c.name for c in fm.characters]
for _ in range(3):
    bpy.ops.freemotion.character_add()
RESULT["added"] = names()
RESULT["sampler_from_prefs"] = [fm.sampler.steps, fm.sampler.guidance_scale]
fm.sampler.steps = 99
bpy.ops.freemotion.sampler_defaults()
RESULT["sampler_reset"] = fm.sampler.steps

empty = bpy.data.objects.new("Marker", None)
bpy.context.scene.collection.objects.link(empty)
fm.active_index = 1
source = fm.characters[1]
source.prompt, source.seed, source.seconds, source.start_frame = "a person jumps", 5, 3.0, 20
source.placement = empty
bpy.ops.freemotion.character_duplicate()
copy = fm.characters[2]
RESULT["duplicated"] = names()
RESULT["copy"] = [copy.prompt, copy.seed, copy.seconds, copy.start_frame, copy.placement.name]
RESULT["copy_has_no_target"] = copy.target is None
RESULT["active_after_duplicate"] = fm.active_index

bpy.ops.freemotion.character_move(direction='UP')
RESULT["moved_up"] = [names(), fm.active_index]
fm.active_index = 0
RESULT["cannot_move_first_up"] = sorted(bpy.ops.freemotion.character_move(direction='UP'))
bpy.ops.freemotion.character_move(direction='DOWN')
RESULT["moved_down"] = [names(), fm.active_index]

fm.active_index = 3
bpy.ops.freemotion.character_remove()
RESULT["removed_last"] = [names(), fm.active_index]
while len(fm.characters):
    bpy.ops.freemotion.character_remove()
RESULT["emptied"] = [names(), fm.active_index]
RESULT["remove_on_empty_polls"] = bpy.ops.freemotion.character_remove.poll()
"""


def test_character_list_operators(extension_zip, tmp_path):
    r = run_bpy(f"ZIP = {str(extension_zip)!r}\n" + LIST_OPERATORS, tmp_path)
    assert r["added"] == ["Character 1", "Character 2", "Character 3"]
    assert r["sampler_from_prefs"] == [7, 2.5] and r["sampler_reset"] == 7
    assert r["duplicated"] == ["Character 1", "Character 2", "Character 2.001", "Character 3"]
    assert r["copy"] == ["a person jumps", 5, 3.0, 20, "Marker"] and r["copy_has_no_target"] is True
    assert r["active_after_duplicate"] == 2
    assert r["moved_up"] == [["Character 1", "Character 2.001", "Character 2", "Character 3"], 1]
    assert r["cannot_move_first_up"] == ["CANCELLED"]
    assert r["moved_down"] == [["Character 2.001", "Character 1", "Character 2", "Character 3"], 1]
    assert r["removed_last"] == [["Character 2.001", "Character 1", "Character 2"], 2]
    assert r["emptied"] == [[], 0] and r["remove_on_empty_polls"] is False


VALIDATION = """
install(ZIP)
rig = sys.modules[EXTENSION_MODULE + ".rig"]
scene = bpy.context.scene
fm = scene.freemotion
prefs = bpy.context.preferences.addons[EXTENSION_MODULE].preferences
status = bpy.context.window_manager.freemotion_status
cases = {}

def check(name):
    before = data_counts()
    message = error_of(bpy.ops.freemotion.generate)
    cases[name] = {
        "message": message,
        "changed": data_counts() != before,
        "status": [status.message, status.is_error],
    }

def link(obj):
    scene.collection.objects.link(obj)
    return obj

check("no_characters")

bpy.ops.freemotion.character_add()
bpy.ops.freemotion.character_add()
first, second = fm.characters[0], fm.characters[1]
second.prompt = "a person waves back"
first.prompt = "   "
check("empty_prompt")
first.prompt = "a person waves"

cube = link(bpy.data.objects.new("Crate", bpy.data.meshes.new("Crate")))
first.target = cube  # a script can assign what the panel's picker would refuse
check("target_not_armature")

bare = link(bpy.data.objects.new("Bare", bpy.data.armatures.new("Bare")))
bpy.context.view_layer.objects.active = bare
bpy.ops.object.mode_set(mode='EDIT')
bone = bare.data.edit_bones.new("Bone")
bone.head, bone.tail = (0, 0, 0), (0, 0, 1)
bpy.ops.object.mode_set(mode='OBJECT')
first.target = bare
check("armature_missing_bones")

good = rig.create_rig("Good")
first.target = good
second.target = good
check("same_armature_twice")
first.target = None
second.target = None

curve = bpy.data.curves.new("Dot", 'CURVE')
spline = curve.splines.new('POLY')
spline.points.add(2)  # three points, all at the origin
dot = link(bpy.data.objects.new("Dot", curve))
first.path = dot
check("degenerate_curve")

empty_curve = link(bpy.data.objects.new("EmptyCurve", bpy.data.curves.new("EmptyCurve", 'CURVE')))
first.path = empty_curve
check("curve_without_points")
first.path = None

marker = link(bpy.data.objects.new("Marker", None))
first.waypoints = marker
check("waypoints_without_keys")
marker.location = (1.0, 0.0, 0.0)
marker.keyframe_insert("location", frame=500)  # long after the character's 4 s
check("waypoints_outside_the_character")
marker.keyframe_insert("location", frame=10)
line = bpy.data.curves.new("Line", 'CURVE')
line.splines.new('POLY').points.add(1)
line.splines[0].points[1].co = (2.0, 0.0, 0.0, 1.0)
first.path = link(bpy.data.objects.new("Line", line))
check("curve_and_waypoints")
first.path = None
first.waypoints = None

first.placement = cube
check("placement_not_armature_or_empty")
first.placement = None

prefs.checkpoint = str(MISSING)
check("checkpoint_missing")
RESULT["cases"] = cases
"""


def test_generate_refuses_bad_input_and_changes_nothing(extension_zip, tmp_path):
    body = f"ZIP = {str(extension_zip)!r}\nMISSING = {str(tmp_path / 'nothing.safetensors')!r}\n"
    cases = run_bpy(body + VALIDATION, tmp_path)["cases"]
    expected = {
        "no_characters": "Add at least one character",
        "empty_prompt": "empty prompt",
        "target_not_armature": "'Crate' is not an armature",
        "armature_missing_bones": "'Bare' cannot be driven",
        "same_armature_twice": "both target 'Good'",
        "degenerate_curve": "'Dot'",
        "curve_without_points": "'EmptyCurve'",
        "waypoints_without_keys": "'Marker' has no location keys",
        "waypoints_outside_the_character": "no way-point falls inside",
        "curve_and_waypoints": "not both",
        "placement_not_armature_or_empty": "must be an armature or an empty",
        "checkpoint_missing": "nothing.safetensors",
    }
    assert set(cases) == set(expected)
    for name, fragment in expected.items():
        case = cases[name]
        assert case["message"].startswith("Error: "), (name, case)
        assert fragment in case["message"], (name, case["message"])
        assert "\n" not in case["message"].strip(), (name, case["message"])
        assert "Traceback" not in case["message"]
        assert case["changed"] is False, name
        assert case["status"][1] is True and case["status"][0] in case["message"], (name, case)
    assert "Character 1" in cases["empty_prompt"]["message"]
    assert "Character 1" in cases["degenerate_curve"]["message"]


def test_cli_fails_with_one_line_and_writes_nothing(tmp_path):
    out = tmp_path / "scene.blend"
    proc = subprocess.run(
        [sys.executable, "-m", "freemotion_blender.cli", "--character", "a person waves", "--character", " "]
        + ["--out", str(out), "--preview", str(tmp_path / "p.png"), "--bvh-dir", str(tmp_path / "bvh")],
        cwd=REPO,
        env=bpy_env(tmp_path / "blender_user"),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 1
    errors = [line for line in proc.stderr.splitlines() if line.startswith("freemotion: error:")]
    assert len(errors) == 1 and "Character 2" in errors[0] and "empty prompt" in errors[0]
    assert "Traceback" not in proc.stderr
    assert not out.exists() and not (tmp_path / "p.png").exists() and not (tmp_path / "bvh").exists()


def test_cli_refuses_steps_with_quality_in_one_line(tmp_path):
    out = tmp_path / "scene.blend"
    proc = subprocess.run(
        [sys.executable, "-m", "freemotion_blender.cli", "--character", "a person waves", "--quality"]
        + ["--steps", "8", "--out", str(out)],
        cwd=REPO,
        env=bpy_env(tmp_path / "blender_user"),
        capture_output=True,
        text=True,
        timeout=120,
    )
    errors = [line for line in proc.stderr.splitlines() if line.startswith("freemotion: error:")]
    assert proc.returncode == 1 and len(errors) == 1 and "--quality" in errors[0] and "--steps" in errors[0]
    assert not out.exists()


PLAN = """
import math

import numpy as np

install(ZIP)
scene_run = sys.modules[EXTENSION_MODULE + ".scene_run"]
scene = bpy.context.scene
fm = scene.freemotion

marker = bpy.data.objects.new("Marker", None)  # an empty turned 90 degrees left: its -Y looks along +X
marker.location = (1.0, 2.0, 0.5)
marker.rotation_euler = (0.0, 0.0, math.pi / 2)
scene.collection.objects.link(marker)
curve = bpy.data.curves.new("Path", 'CURVE')
spline = curve.splines.new('POLY')
spline.points.add(1)
spline.points[0].co = (0.0, 0.0, 0.0, 1.0)
spline.points[1].co = (0.0, 3.0, 0.0, 1.0)  # towards Blender +Y, which is model -Z
path = bpy.data.objects.new("Path", curve)
path.location = (2.0, 0.0, 0.0)
scene.collection.objects.link(path)
bpy.context.view_layer.update()

for _ in range(2):
    bpy.ops.freemotion.character_add()
first, second = fm.characters
first.prompt, first.seconds, first.placement, first.seed = "  a person waves  ", 1.5, marker, 4
second.prompt, second.seconds, second.path = "a person walks", 2.0, path
fm.interaction = " two friends meet "
fm.sampler.steps, fm.sampler.guidance_scale, fm.sampler.control_strength = 12, 2.0, 0.5
fm.sampler.face_path, fm.sampler.plant_feet, fm.sampler.implicit_control = False, False, True
plan = scene_run.build_plan(scene)
people = plan.request.people
RESULT["texts"] = [p.text for p in people]
RESULT["frames"] = [p.frames for p in people]
RESULT["seeds"] = [p.seed for p in people]
placement = people[0].placement
RESULT["placement"] = [placement.x, placement.z, placement.heading]
RESULT["second_placement"] = people[1].placement
RESULT["path_shape"] = list(people[1].path.shape)
RESULT["path_ends"] = [people[1].path[0].tolist(), people[1].path[-1].tolist()]
steps = np.linalg.norm(np.diff(people[1].path, axis=0), axis=1)
RESULT["path_even"] = float(steps.max() - steps.min())
RESULT["first_path"] = people[0].path
s = plan.request.settings
RESULT["settings"] = [s.steps, s.guidance_scale, s.control_strength, plan.request.interaction_text]
RESULT["toggles"] = [s.face_path, s.plant_feet, s.implicit_control]
RESULT["characters"] = [[c.label, c.name, c.start_frame, c.target] for c in plan.characters]
"""


def test_plan_maps_blender_space_to_model_space(extension_zip, tmp_path):
    r = run_bpy(f"ZIP = {str(extension_zip)!r}\n" + PLAN, tmp_path)
    assert r["texts"] == ["a person waves", "a person walks"]
    assert r["frames"] == [45, 60] and r["seeds"] == [4, 1]
    x, z, heading = r["placement"]
    assert x == pytest.approx(1.0) and z == pytest.approx(-2.0) and heading == pytest.approx(math.pi / 2)
    assert r["second_placement"] is None and r["first_path"] is None
    assert r["path_shape"] == [60, 2]
    start, end = r["path_ends"]
    assert start == pytest.approx([2.0, 0.0], abs=1e-6) and end == pytest.approx([2.0, -3.0], abs=1e-6)
    assert r["path_even"] < 1e-6
    assert r["settings"] == [12, 2.0, 0.5, "two friends meet"]
    assert r["toggles"] == [False, False, True]
    assert r["characters"] == [
        ["Character 1", "Character 1", 1, None],
        ["Character 2", "Character 2", 1, None],
    ]
