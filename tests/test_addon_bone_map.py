"""The bone map editor: filled from detection, edited with the rig's bones, saved with the
.blend, round-tripped through JSON, and used by Generate for a rig detection does not know."""

from __future__ import annotations

import json

import pytest
from addon_harness import run_bpy

pytestmark = pytest.mark.bpy

EDITOR = """
install(ZIP)
rig = sys.modules[EXTENSION_MODULE + ".rig"]
scene_run = sys.modules[EXTENSION_MODULE + ".scene_run"]
scene = bpy.context.scene
fm = scene.freemotion
hero = rig.create_rig("Hero")
for _ in range(2):
    bpy.ops.freemotion.character_add()
first, second = fm.characters
first.prompt = second.prompt = "a person waves"
first.target = hero
fm.active_index = 0
assert bpy.ops.freemotion.bone_map_fill() == {"FINISHED"}
RESULT["filled"] = {p.joint: p.bone for p in first.bone_pairs}
assert bpy.ops.freemotion.bone_map_export("EXEC_DEFAULT", filepath=OUT) == {"FINISHED"}
# A rig detection no longer knows: its head bone renamed; the map is edited to match.
hero.data.bones["head"].name = "Kopf"
next(p for p in first.bone_pairs if p.joint == "head").bone = "Kopf"
plan = scene_run.build_plan(scene)
RESULT["planned_head"] = plan.characters[0].bone_map.bones["head"]
first.use_bone_map = False
RESULT["undetected"] = error_of(bpy.ops.freemotion.generate)
other = rig.create_rig("Other")
second.target = other
fm.active_index = 1
assert bpy.ops.freemotion.bone_map_import("EXEC_DEFAULT", filepath=OUT) == {"FINISHED"}
RESULT["imported"] = {p.joint: p.bone for p in second.bone_pairs}
RESULT["imported_on"] = second.use_bone_map
bpy.ops.wm.save_as_mainfile(filepath=BLEND)
bpy.ops.wm.open_mainfile(filepath=BLEND)
RESULT["saved"] = len(bpy.context.scene.freemotion.characters[1].bone_pairs)
"""


def test_the_bone_map_editor_round_trips_and_drives_an_unknown_rig(extension_zip, tmp_path):
    out, blend = tmp_path / "map.json", tmp_path / "scene.blend"
    head = f"ZIP = {str(extension_zip)!r}\nOUT = {str(out)!r}\nBLEND = {str(blend)!r}\n"
    r = run_bpy(head + EDITOR, tmp_path)
    assert len(r["filled"]) == 22 and r["filled"]["left_knee"] == "left_knee"  # the own rig's names
    assert json.loads(out.read_text()) == r["filled"]
    assert r["planned_head"] == "Kopf"
    assert "cannot be driven" in r["undetected"]
    assert r["imported"] == r["filled"] and r["imported_on"] is True
    assert r["saved"] == 22
