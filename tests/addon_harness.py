"""Shared by the add-on tests: build the extension zip, run bpy code in a fresh subprocess.

Every bpy test runs in its own Python process with a temporary Blender user folder
(``BLENDER_USER_RESOURCES``, read when bpy is imported), so installing the extension, its
preferences and any registered class never leak between tests or into the user's Blender. The
child runs from a temporary folder without PYTHONPATH, so an installed extension can only import
the core that travels inside its zip.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
EXTENSION_MODULE = "bl_ext.user_default.freemotion"
SITE_PACKAGES = Path(importlib.util.find_spec("numpy").origin).parents[1]

PRELUDE = '''
import json
import sys

import bpy  # first: it puts Blender's script modules (addon_utils) on sys.path
import addon_utils

EXTENSION_MODULE = {module!r}
RESULT = {{}}


def install(zip_path):
    """Install the zip into the user repository, as Edit > Preferences > Install from Disk does."""
    result = bpy.ops.extensions.package_install_files(
        filepath=str(zip_path), repo="user_default", enable_on_install=True
    )
    assert result == {{'FINISHED'}}, result
    assert EXTENSION_MODULE in bpy.context.preferences.addons, list(bpy.context.preferences.addons.keys())
    return sys.modules[EXTENSION_MODULE]


def error_of(call, *args, **kwargs):
    """Run an operator call that must fail; return the message it reported."""
    try:
        result = call(*args, **kwargs)
    except RuntimeError as exc:
        return str(exc).strip()
    raise AssertionError(f"expected an error report, the operator returned {{result}}")


def data_counts():
    """How many of each kind of datablock a run could create."""
    d = bpy.data
    return {{name: len(getattr(d, name)) for name in ("objects", "actions", "armatures", "meshes", "curves")}}

'''

EPILOGUE = """
for _module in list(bpy.context.preferences.addons.keys()):
    if _module.startswith("bl_ext."):
        addon_utils.disable(_module, default_set=True)
print("RESULT " + json.dumps(RESULT, default=str), flush=True)
"""


class BpyScriptError(AssertionError):
    pass


def bpy_env(user_dir: Path, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("BLENDER_", "PYTHON"))}
    env["BLENDER_USER_RESOURCES"] = str(user_dir)
    env.update(extra)
    return env


def run_bpy(
    body: str,
    tmp_path: Path,
    *,
    timeout: float = 300,
    cwd: Path | None = None,
    python_args: tuple[str, ...] = (),
    env: dict[str, str] | None = None,
    name: str = "script",
) -> dict:
    """Run ``body`` (after PRELUDE) in a new Python with bpy; return the dict it left in RESULT."""
    script = tmp_path / f"{name}.py"
    script.write_text(PRELUDE.format(module=EXTENSION_MODULE) + textwrap.dedent(body) + EPILOGUE)
    proc = subprocess.run(
        [sys.executable, *python_args, str(script)],
        cwd=cwd or tmp_path,
        env=env or bpy_env(tmp_path / "blender_user"),
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    lines = [line for line in proc.stdout.splitlines() if line.startswith("RESULT ")]
    if proc.returncode != 0 or not lines:
        tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-40:])
        raise BpyScriptError(f"bpy script failed (exit status {proc.returncode}):\n{tail}")
    return json.loads(lines[-1][len("RESULT ") :])


def no_torch_python(tmp_path: Path) -> tuple[tuple[str, ...], dict[str, str]]:
    """(python args, env) for a Python that has bpy and numpy and nothing else, like a fresh Blender."""
    root = tmp_path / "site_without_torch"
    root.mkdir(exist_ok=True)
    for name in ("bpy", "numpy", "numpy.libs"):
        source = SITE_PACKAGES / name
        if source.exists() and not (root / name).exists():
            (root / name).symlink_to(source)
    return ("-S",), bpy_env(tmp_path / "blender_user", PYTHONPATH=str(root))


def build_zip(out_dir: Path) -> Path:
    """Build the extension zip with the repo's build.py into ``out_dir``."""
    spec = importlib.util.spec_from_file_location("freemotion_build", REPO / "build.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.build(out_dir)
