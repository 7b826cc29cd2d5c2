"""Add Crowd in the installed extension: characters with start empties that keep their spacing,
stay in their area or on a mesh's top, face as asked; bad layouts change nothing; the CLI's
--crowd makes one BVH per person."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest
from addon_harness import REPO, bpy_env, run_bpy

pytestmark = pytest.mark.bpy


CROWD = """
install(ZIP)
scene_run = sys.modules[EXTENSION_MODULE + ".scene_run"]
scene = bpy.context.scene
fm = scene.freemotion
bpy.ops.freemotion.character_add()
fm.characters[0].prompt = "a person dances"
scene.cursor.location = (2.0, 1.0, 0.0)
crowd = fm.crowd
crowd.count, crowd.radius, crowd.spacing = 12, 4.0, 1.2
crowd.prompts = "a person walks forward; a person waves"
crowd.facing = "TOWARD"
assert bpy.ops.freemotion.crowd_add() == {"FINISHED"}
items = list(fm.characters)
RESULT["prompts"] = [c.prompt for c in items]
RESULT["points"] = [list(c.placement.location) for c in items[1:]]
RESULT["headings"] = [c.placement.rotation_euler.z for c in items[1:]]
RESULT["collections"] = [c.users_collection[0].name for c in (i.placement for i in items[1:])]
RESULT["seeds"] = [c.seed for c in items[1:]]
plan = scene_run.build_plan(scene)
RESULT["plan"] = [[p.placement.x, p.placement.z] for p in plan.request.people[1:]]
before = data_counts()
crowd.count, crowd.radius = 200, 1.0
RESULT["error"] = error_of(bpy.ops.freemotion.crowd_add)
RESULT["unchanged"] = data_counts() == before and len(fm.characters) == 13

bpy.ops.mesh.primitive_plane_add(size=10.0)
bpy.ops.mesh.primitive_cube_add(size=2.0, location=(0.0, 0.0, 1.0))
block = bpy.context.object
bpy.ops.object.select_all(action="DESELECT")
crowd.count, crowd.spacing = 30, 1.0
crowd.surface = None
for obj in bpy.data.objects:
    if obj.type == "MESH" and obj is not block:
        crowd.surface = obj
plane = crowd.surface
# Join the block into the plane so that one mesh has a floor and a 2 m high box on it.
with bpy.context.temp_override(active_object=plane, selected_editable_objects=[plane, block]):
    bpy.ops.object.join()
fm.characters.clear()
assert bpy.ops.freemotion.crowd_add() == {"FINISHED"}
RESULT["surface"] = [list(c.placement.location) for c in fm.characters]
RESULT["ground"] = sorted({c.ground.name for c in fm.characters})
"""


def test_add_crowd_places_characters_apart_in_their_area_facing_as_asked(extension_zip, tmp_path):
    r = run_bpy(f"ZIP = {str(extension_zip)!r}\n" + CROWD, tmp_path)
    assert r["prompts"][0] == "a person dances"  # the characters already there are kept
    assert r["prompts"][1:] == ["a person walks forward", "a person waves"] * 6
    p = np.array(r["points"])
    gaps = np.linalg.norm(p[:, None, :2] - p[None, :, :2], axis=-1)[~np.eye(12, dtype=bool)]
    assert gaps.min() >= 1.2 and np.linalg.norm(p[:, :2] - [2.0, 1.0], axis=-1).max() <= 4.0
    # Each empty's -Y axis points at the cursor: it is the direction a placement faces.
    h = np.array(r["headings"])
    facing = np.stack([np.sin(h), -np.cos(h)], -1)
    inward = ([2.0, 1.0] - p[:, :2]) / np.linalg.norm([2.0, 1.0] - p[:, :2], axis=-1, keepdims=True)
    assert np.allclose(facing, inward, atol=1e-5)
    assert set(r["collections"]) == {"FreeMotion Crowd"} and r["seeds"] == list(range(12))
    assert np.allclose(r["plan"], p[:, :2] * [1.0, -1.0], atol=1e-5)  # model (x, z) = Blender (x, -y)
    assert "do not fit" in r["error"] and r["unchanged"]
    s = np.array(r["surface"])
    on_block = (np.abs(s[:, :2]) < 1.0).all(axis=1)
    assert len(s) == 30 and on_block.any()
    assert np.allclose(s[on_block, 2], 2.0, atol=1e-5) and np.allclose(s[~on_block, 2], 0.0, atol=1e-5)
    inside = (np.abs(s[:, :2]) < 1.0 - 1e-6).all(axis=1) & (s[:, 2] < 2.0 - 1e-6)
    assert not inside.any()  # nobody stands inside the block
    assert r["ground"] == ["Plane"]  # and they walk on the mesh, not only start on it


@pytest.mark.slow
def test_cli_crowd_writes_one_bvh_per_person(tmp_path):
    import subprocess

    out = tmp_path / "crowd"
    args = [sys.executable, "-m", "freemotion_blender.cli", "--crowd", "12", "--character", "a person walks"]
    args += ["--character", "a person waves", "--formation", "grid", "--seconds", "1", "--steps", "2"]
    args += ["--out", str(out / "crowd.blend"), "--bvh-dir", str(out / "bvh")]
    done = subprocess.run(args, cwd=REPO, env=bpy_env(tmp_path / "user"), capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    files = sorted((out / "bvh").glob("*.bvh"))
    assert len(files) == 12
    roots = []
    for f in files:
        lines = f.read_text().splitlines()
        first = lines[lines.index("MOTION") + 3].split()
        roots.append([float(first[0]) / 100, float(first[2]) / 100])  # cm -> m
    roots = np.array(roots)
    gaps = np.linalg.norm(roots[:, None] - roots[None], axis=-1)[~np.eye(12, dtype=bool)]
    assert gaps.min() > 0.5  # people start at their grid points, not on top of each other
    assert math.isfinite(float(np.abs(roots).max()))
