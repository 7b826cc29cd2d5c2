"""The panel's Library section: Teach refuses what a user can fix (writing nothing, the model in
use unchanged), FBX takes come through Blender's importer as BVH core reads (the file left as it
was), a cancelled run writes nothing, and a tiny library is taught end to end through the operator
(the preferences then point at the new checkpoint)."""

from __future__ import annotations

import numpy as np
import pytest
from addon_harness import REPO, run_bpy

from core import bvh
from core.rotations import axis_angle_to_matrix

pytestmark = pytest.mark.bpy


def write_take(path, seconds=2.0, fps=30.0, seed=0):
    """A short synthetic take of the canonical body, written with core.bvh (centimetres)."""
    rng = np.random.default_rng(seed)
    frames = int(seconds * fps)
    t = np.arange(frames) / fps
    base = rng.normal(size=(22, 3)) * 0.1
    swing = np.sin(2 * np.pi * t)[:, None, None] * rng.normal(size=(1, 22, 3)) * 0.2
    rot = axis_angle_to_matrix(base[None] + swing)
    rot[:, 0] = np.eye(3)
    root = np.stack([np.zeros(frames), np.full(frames, 0.95) + 0.2 * np.sin(3 * t), 0.5 * t], -1)
    path.parent.mkdir(parents=True, exist_ok=True)
    bvh.write(path, bvh.canonical_clip(rot, root, fps=fps))
    return path


def tiny_library(root):
    write_take(root / "jump_forward" / "Jump_Forward_01.bvh", seed=1)
    write_take(root / "jump_forward" / "Jump_Forward_02.bvh", seed=2)
    return root


# The add-on from this checkout (not the zip): teaching needs parts of core (core.data,
# core.training) that build.py leaves out of the extension.
SOURCE = f"""
sys.path.insert(0, {str(REPO)!r})
EXTENSION_MODULE = "freemotion_blender"


def install(_zip=None):
    assert addon_utils.enable(EXTENSION_MODULE, default_set=True) is not None
    return sys.modules[EXTENSION_MODULE]

"""

REFUSALS = """
import os
from pathlib import Path

install(ZIP)
prefs = bpy.context.preferences.addons[EXTENSION_MODULE].preferences
status = bpy.context.window_manager.freemotion_teach
lib = bpy.context.scene.freemotion.library
RESULT["defaults"] = [lib.minutes, lib.output, lib.overwrite]
prefs.checkpoint = ""
cases = {}

def files():
    return sorted(str(p.relative_to(ROOT)) for p in Path(ROOT).rglob("*") if p.is_file())

def check(name):
    before, checkpoint = files(), prefs.checkpoint
    message = error_of(bpy.ops.freemotion.teach)
    cases[name] = {
        "message": message,
        "written": files() != before,
        "checkpoint_changed": prefs.checkpoint != checkpoint,
        "status": [status.message, status.is_error, status.running],
    }

lib.output = str(Path(OUT) / "taught.safetensors")
lib.folder = ""
check("no_folder")
lib.folder = str(Path(ROOT) / "nowhere")
check("missing_folder")
lib.folder = LIBRARY
for name, minutes in (("minutes_low", 0.5), ("minutes_high", 500.0), ("minutes_zero", 0.0)):
    lib.minutes = minutes
    check(name)
lib.minutes = float("nan")
RESULT["nan_stored"] = lib.minutes != lib.minutes
if RESULT["nan_stored"]:
    check("minutes_nan")
lib.minutes = 20.0
lib.output = str(Path(OUT) / "taught.bin")
check("not_safetensors")
lib.output = str(Path(LIBRARY) / "inside.safetensors")
check("inside_library")
existing = Path(OUT) / "existing.safetensors"
existing.write_bytes(b"the studio's earlier model")
lib.output = str(existing)
check("existing_output")
RESULT["existing_kept"] = existing.read_bytes() == b"the studio's earlier model"
alone = Path(OUT) / "half.json"
alone.write_text("{}")
lib.output = str(Path(OUT) / "half.safetensors")
check("existing_json")
lib.output = str(Path(OUT) / "new.safetensors")
prefs.checkpoint = str(Path(ROOT) / "gone.safetensors")
check("base_missing")
prefs.checkpoint = ""
(Path(LIBRARY) / "extra.fbx").write_bytes(b"a take from another program")
arm = bpy.data.objects.new("Rig", bpy.data.armatures.new("Rig"))
bpy.context.scene.collection.objects.link(arm)
bpy.context.view_layer.objects.active = arm
bpy.ops.object.mode_set(mode="EDIT")
check("fbx_outside_object_mode")
bpy.ops.object.mode_set(mode="OBJECT")
(Path(LIBRARY) / "extra.fbx").unlink()
RESULT["cases"] = cases
RESULT["poll_while_idle"] = bpy.ops.freemotion.teach_cancel.poll()
"""


def test_teach_refuses_bad_input_and_writes_nothing(extension_zip, tmp_path):
    library, out = tiny_library(tmp_path / "library"), tmp_path / "out"
    out.mkdir()
    body = (
        f"ZIP = {str(extension_zip)!r}\nROOT = {str(tmp_path)!r}\nLIBRARY = {str(library)!r}\n"
        f"OUT = {str(out)!r}\n"
    )
    r = run_bpy(body + REFUSALS, tmp_path)
    assert r["defaults"] == [20.0, "//freemotion_taught.safetensors", False]
    expected = {
        "no_folder": "Choose the library folder",
        "missing_folder": "nowhere does not exist",
        "minutes_low": "Minutes must be from 1 to 240",
        "minutes_high": "Minutes must be from 1 to 240",
        "minutes_zero": "Minutes must be from 1 to 240",
        "not_safetensors": "must end with .safetensors",
        "inside_library": "outside the library folder",
        "existing_output": "existing.safetensors exists already",
        "existing_json": "half.json exists already",
        "base_missing": "gone.safetensors",
        "fbx_outside_object_mode": "Object Mode",
    }
    if r["nan_stored"]:
        expected["minutes_nan"] = "Minutes must be from 1 to 240"
    cases = r["cases"]
    assert set(cases) == set(expected)
    for name, fragment in expected.items():
        case = cases[name]
        assert case["message"].startswith("Error: "), (name, case)
        assert fragment in case["message"], (name, case["message"])
        assert "\n" not in case["message"].strip() and "Traceback" not in case["message"], name
        assert case["written"] is False and case["checkpoint_changed"] is False, name
        assert case["status"][1] is True and case["status"][2] is False, name
        assert case["status"][0] in case["message"], name
    assert "Overwrite" in cases["existing_output"]["message"]
    assert r["existing_kept"] is True
    assert r["poll_while_idle"] is False


FBX = """
import math
from pathlib import Path

import numpy as np

install(ZIP)
rig = sys.modules[EXTENSION_MODULE + ".rig"]
fbx_bvh = sys.modules[EXTENSION_MODULE + ".fbx_bvh"]
scene = bpy.context.scene
scene.render.fps = 30
arm = rig.create_rig("Take")
arm.location, arm.rotation_euler = (1.0, 2.0, 0.0), (0.0, 0.0, 0.7)
for frame, angle in ((1, 0.0), (15, 0.8), (30, -0.5)):
    pelvis = arm.pose.bones["pelvis"]
    pelvis.location = (0.0, 0.3 * angle, 0.2 * angle)
    pelvis.keyframe_insert("location", frame=frame)
    for name in ("left_knee", "right_shoulder", "spine1"):
        bone = arm.pose.bones[name]
        bone.rotation_quaternion = (math.cos(angle), math.sin(angle), 0.0, 0.0)
        bone.keyframe_insert("rotation_quaternion", frame=frame)

def world(frame):
    scene.frame_set(frame)
    matrix = np.array(arm.matrix_world)
    return [(matrix @ np.array([*b.head, 1.0]))[:3].tolist() for b in arm.pose.bones]

RESULT["names"] = [b.name for b in arm.pose.bones]
RESULT["reference"] = [world(f) for f in range(1, 31)]
for obj in bpy.context.selected_objects:
    obj.select_set(False)
arm.select_set(True)
bpy.context.view_layer.objects.active = arm
take = Path(ROOT) / "take.fbx"
bpy.ops.export_scene.fbx(filepath=str(take), use_selection=True, bake_anim=True, add_leaf_bones=False)
cube = bpy.data.objects.new("Crate", bpy.data.meshes.new("Crate"))
scene.collection.objects.link(cube)
for obj in bpy.context.selected_objects:
    obj.select_set(False)
cube.select_set(True)
bpy.context.view_layer.objects.active = cube
still = Path(ROOT) / "still.fbx"
bpy.ops.export_scene.fbx(filepath=str(still), use_selection=True)
broken = Path(ROOT) / "broken.fbx"
broken.write_bytes(b"not an fbx file at all")

# The user's state, which a conversion must leave as it was.
scene.render.fps = 24
scene.frame_set(7)
arm.select_set(True)
bpy.context.view_layer.objects.active = arm

def state():
    d = bpy.data
    return {
        "data": data_counts(),
        "more": [len(d.materials), len(d.collections), len(d.scenes), len(d.images), len(d.cameras)],
        "scene": [scene.render.fps, scene.render.fps_base, scene.frame_current],
        "active": bpy.context.view_layer.objects.active.name,
        "selected": sorted(o.name for o in bpy.context.selected_objects),
        "collection": bpy.context.view_layer.active_layer_collection.name,
    }

before = state()
out = fbx_bvh.convert_fbx(take, Path(ROOT), "converted")
RESULT["unchanged"] = state() == before
RESULT["state"] = [before, state()]
RESULT["out"] = str(out)
errors = {}
for path in (still, broken):
    try:
        fbx_bvh.convert_fbx(path, Path(ROOT))
        errors[path.name] = None
    except fbx_bvh.FBXError as exc:
        errors[path.name] = str(exc)
RESULT["errors"] = errors
RESULT["unchanged_after_errors"] = state() == before
RESULT["leftovers"] = sorted(p.name for p in Path(ROOT).glob("*.bvh"))
RESULT["found"] = [p.name for p in fbx_bvh.fbx_files(Path(ROOT))]
"""


def test_fbx_takes_become_bvh_in_model_axes_and_the_file_is_left_as_it_was(extension_zip, tmp_path):
    r = run_bpy(f"ZIP = {str(extension_zip)!r}\nROOT = {str(tmp_path)!r}\n" + FBX, tmp_path)
    assert r["unchanged"] is True, r["state"]
    clip = bvh.read(r["out"])
    assert clip.num_frames == 30 and abs(clip.fps - 30.0) < 1e-3
    model = clip.global_positions()[:, [clip.index(n) for n in r["names"]]] / 100.0  # centimetres
    blender = np.stack([model[..., 0], -model[..., 2], model[..., 1]], -1)  # model (x, y, z) -> Blender
    assert np.abs(blender - np.array(r["reference"])).max() < 1e-4  # world space, every frame
    errors = r["errors"]
    assert "no armature" in errors["still.fbx"]
    assert "could not read" in errors["broken.fbx"]
    assert r["unchanged_after_errors"] is True
    assert r["leftovers"] == ["converted.bvh"]  # nothing half-written for the failures
    assert r["found"] == ["broken.fbx", "still.fbx", "take.fbx"]


CANCEL = """
from pathlib import Path

install()
library = sys.modules[EXTENSION_MODULE + ".library"]
lib = bpy.context.scene.freemotion.library
lib.folder, lib.minutes, lib.output = LIBRARY, 5.0, OUT
plan = library.plan_teach(bpy.context)
RESULT["plan"] = [str(plan.library), str(plan.out), plan.minutes, plan.base, plan.overwrite]
job = library.TeachJob(plan, 1)
job.cancel_event.set()
job.run()
RESULT["job"] = [job.cancelled, job.error, job.report]
folder = Path(OUT).parent
RESULT["written"] = sorted(p.name for p in folder.iterdir()) if folder.exists() else []
"""


def test_a_cancelled_run_writes_nothing(tmp_path):
    library = tiny_library(tmp_path / "library")
    out = tmp_path / "out" / "taught.safetensors"
    body = SOURCE + f"LIBRARY = {str(library)!r}\nOUT = {str(out)!r}\n" + CANCEL
    r = run_bpy(body, tmp_path, cwd=REPO)
    assert r["plan"] == [str(library), str(out), 5.0, None, False]
    cancelled, error, report = r["job"]
    assert cancelled is True and report is None and "cancelled" in error.lower()
    assert r["written"] == []


TEACH = """
from pathlib import Path

install()
prefs = bpy.context.preferences.addons[EXTENSION_MODULE].preferences
prefs.threads = 1
vocabulary = sys.modules[EXTENSION_MODULE + ".vocabulary"]
lib = bpy.context.scene.freemotion.library
lib.folder, lib.minutes, lib.output = LIBRARY, MINUTES, OUT
RESULT["result"] = sorted(bpy.ops.freemotion.teach())
status = bpy.context.window_manager.freemotion_teach
RESULT["status"] = [status.message, status.is_error, status.running]
RESULT["checkpoint"] = prefs.checkpoint
names = [item[0] for item in vocabulary.action_items(vocabulary.preferences.checkpoint(), "person")]
RESULT["known_now"] = names
RESULT["library_files"] = sorted(str(p.relative_to(LIBRARY)) for p in Path(LIBRARY).rglob("*"))
lib.overwrite = False
RESULT["again"] = error_of(bpy.ops.freemotion.teach)
"""


@pytest.mark.slow
def test_teach_a_tiny_library_through_the_operator(tmp_path):
    library = tiny_library(tmp_path / "library")
    out = tmp_path / "models" / "taught.safetensors"
    # 2 minutes: core keeps 15 s for writing and first samples the base model's own vocabulary
    # (about a minute on one core) before any step is taught.
    body = SOURCE + f"LIBRARY = {str(library)!r}\nOUT = {str(out)!r}\nMINUTES = 2.0\n" + TEACH
    r = run_bpy(body, tmp_path, cwd=REPO, timeout=600)
    assert r["result"] == ["FINISHED"], r["status"]
    assert out.is_file() and out.with_suffix(".json").is_file()
    assert r["checkpoint"] == str(out.resolve())
    message, is_error, running = r["status"]
    assert message.startswith("Taught 1 action (jump forward) from 2 clips") and not is_error and not running
    assert "Generate now uses taught.safetensors" in message
    assert "jump forward" in r["known_now"] and "walks" in r["known_now"]  # the base's actions kept
    assert r["library_files"] == [
        "jump_forward",
        "jump_forward/Jump_Forward_01.bvh",
        "jump_forward/Jump_Forward_02.bvh",
    ]
    assert "exists already" in r["again"]
