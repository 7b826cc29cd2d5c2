"""FreeMotion: number-free text-to-motion for any number of characters, keyed onto armatures.

Registration only; one list of classes in dependency order (property groups before the
properties that point at them, operators before the panels that show them).
"""

from __future__ import annotations

import bpy

from . import operators, preferences, properties, ui

classes = (
    *properties.classes,
    *preferences.classes,
    *operators.classes,
    *ui.classes,
)


def register() -> None:
    for cls in classes:
        bpy.utils.register_class(cls)
    properties.register_properties()


def unregister() -> None:
    operators.unregister_jobs()
    preferences.unregister_installer()
    properties.unregister_properties()
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
