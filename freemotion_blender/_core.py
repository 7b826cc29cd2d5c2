"""The one place the add-on imports FreeMotion's core from.

In the built extension core travels inside this package (``<package>.core``) and is imported
relatively, as Blender's extension rules require; in a source checkout it is the top-level
``core`` package beside ``freemotion_blender``. The choice is made once, here, by asking the
import system which of the two exists, so no other module needs a fallback or a sys.path edit.

Only the numpy-only core modules are imported eagerly: ``generate`` (and through it torch) is
loaded on demand, so the add-on registers in a Blender that has no torch yet.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from types import ModuleType

EMBEDDED = importlib.util.find_spec(f"{__package__}.core") is not None
if not EMBEDDED and importlib.util.find_spec("core") is None:
    raise ImportError(
        "FreeMotion's core package was not found: install the add-on from the zip that build.py "
        "makes, or run from the root of a source checkout."
    )


def loaded(name: str) -> ModuleType | None:
    """The core submodule ``name`` if something imported it already; never imports it."""
    return sys.modules.get(f"{__package__}.core.{name}" if EMBEDDED else f"core.{name}")


def load(name: str) -> ModuleType:
    """Import the core submodule ``name`` (for example ``"generate"`` or ``"bvh"``)."""
    if EMBEDDED:
        return importlib.import_module(f".core.{name}", __package__)
    return importlib.import_module(f"core.{name}")


scene = load("scene")
skeleton = load("skeleton")
layout = load("layout")
rig_table = load("rig_table")
