"""Actions in sequence through the add-on: the panel's action list reaches the request (a path
covers every action, Duplicate copies the list) and the CLI's --then keys one longer take."""

from __future__ import annotations

import subprocess
import sys

import pytest
from addon_harness import REPO, bpy_env, run_bpy

pytestmark = pytest.mark.bpy


PLAN = """
install(ZIP)
scene_run = sys.modules[EXTENSION_MODULE + ".scene_run"]
scene = bpy.context.scene
fm = scene.freemotion
bpy.ops.freemotion.character_add()
item = fm.characters[0]
item.prompt, item.seconds = "a person walks forward", 4.0
for prompt, seconds in (("a person waves", 3.0), ("a person bows", 2.5)):
    bpy.ops.freemotion.action_add()
    item.actions[-1].prompt, item.actions[-1].seconds = prompt, seconds
bpy.ops.freemotion.action_move(direction="UP")  # the bow first, then the wave
bpy.ops.curve.primitive_bezier_curve_add()
item.path = bpy.context.object
plan = scene_run.build_plan(scene)
spec = plan.request.people[0]
RESULT["then"] = [[a.text, a.frames] for a in spec.then]
RESULT["path_rows"] = len(spec.path)
bpy.ops.freemotion.character_duplicate()
RESULT["copied"] = [[a.prompt, a.seconds] for a in fm.characters[1].actions]
fm.characters[0].actions[0].prompt = "  "
RESULT["error"] = error_of(bpy.ops.freemotion.generate)
"""


def test_the_action_list_reaches_the_request(extension_zip, tmp_path):
    r = run_bpy(f"ZIP = {str(extension_zip)!r}\n" + PLAN, tmp_path)
    assert r["then"] == [["a person bows", 75], ["a person waves", 90]]
    assert r["path_rows"] == 120 + 75 + 90
    assert r["copied"] == [["a person bows", 2.5], ["a person waves", 3.0]]
    assert "action 2 has an empty prompt" in r["error"]


@pytest.mark.slow
def test_cli_then_keys_one_take_of_every_action(tmp_path):
    out = tmp_path / "seq"
    args = [sys.executable, "-m", "freemotion_blender.cli", "--character", "a person walks forward"]
    args += ["--then", "a person waves with the right hand", "--seconds", "2", "--then", "a person jogs"]
    args += ["--seconds", "1.5", "--steps", "2", "--out", str(out / "s.blend"), "--bvh-dir", str(out / "bvh")]
    done = subprocess.run(args, cwd=REPO, env=bpy_env(tmp_path / "user"), capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    (bvh,) = (out / "bvh").glob("*.bvh")
    frames = next(line for line in bvh.read_text().splitlines() if line.startswith("Frames:"))
    assert int(frames.split()[1]) == 120 + 60 + 45  # the walk at the default 4 s, then 2 s and 1.5 s
    bad = subprocess.run(
        [*args[:3], "--then", "a person bows", "--out", str(out / "t.blend")],
        cwd=REPO,
        env=bpy_env(tmp_path / "user2"),
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and "--then must follow a --character" in bad.stderr
