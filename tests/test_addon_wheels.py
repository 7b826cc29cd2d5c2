"""The extension zip with its dependencies bundled as wheels (``python build.py --wheels``): its
manifest lists them for one platform, and installed into a Blender that has no torch, with
network access off, the add-on generates."""

from __future__ import annotations

import subprocess
import sys
import tomllib
import zipfile

import pytest
from addon_harness import REPO, SITE_PACKAGES, no_torch_python, run_bpy

pytestmark = [pytest.mark.bpy, pytest.mark.slow]


@pytest.fixture(scope="module")
def wheels_zip(tmp_path_factory):
    sys.path.insert(0, str(REPO))
    try:
        import build
    finally:
        sys.path.remove(str(REPO))
    try:
        return build.build_with_wheels("linux-x64", tmp_path_factory.mktemp("wheels"))
    except RuntimeError as exc:  # pip cannot fetch the pinned wheels on this machine
        pytest.skip(str(exc))


GENERATE = """
install(ZIP)
import importlib.util
RESULT["online"] = bpy.app.online_access
RESULT["torch_from"] = importlib.util.find_spec("torch").origin
scene = bpy.context.scene
fm = scene.freemotion
bpy.ops.freemotion.character_add()
fm.characters[0].prompt, fm.characters[0].seconds = "a person waves", 1.0
fm.sampler.steps = 2
RESULT["generate"] = list(bpy.ops.freemotion.generate())
RESULT["keyed"] = fm.characters[0].target is not None and fm.characters[0].target.animation_data.action.name
"""


def test_the_wheels_zip_lists_its_wheels_and_generates_without_torch_installed(wheels_zip, tmp_path):
    with zipfile.ZipFile(wheels_zip) as zf:
        manifest = tomllib.loads(zf.read("blender_manifest.toml").decode())
        names = set(zf.namelist())
    assert manifest["platforms"] == ["linux-x64"]
    assert all(w.removeprefix("./") in names for w in manifest["wheels"])
    assert any("torch-2.13.0+cpu" in w for w in manifest["wheels"])
    assert not any("numpy" in w for w in manifest["wheels"])  # Blender's own
    validator = (
        SITE_PACKAGES / "bpy" / "4.5" / "scripts" / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py"
    )
    checked = subprocess.run(
        [sys.executable, str(validator), "validate", str(wheels_zip)], capture_output=True, text=True
    )
    assert checked.returncode == 0 and "Success" in checked.stdout, checked.stdout + checked.stderr
    args, env = no_torch_python(tmp_path)
    r = run_bpy(f"ZIP = {str(wheels_zip)!r}\n" + GENERATE, tmp_path, python_args=args, env=env, timeout=900)
    assert r["online"] is False
    assert "extensions" in r["torch_from"]  # the bundled wheel, not a torch of the system's
    assert r["generate"] == ["FINISHED"] and r["keyed"]
