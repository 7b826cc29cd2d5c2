"""What the FreeMotion panel edits: the characters of a scene, the shared prompt, sampler settings.

Scene data (saved in the .blend, part of undo): ``scene.freemotion``. Run status (progress, the
status line) lives on the window manager, ``window_manager.freemotion_status``, so it is neither
saved nor rolled back by undo.
"""

from __future__ import annotations

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    FloatProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from ._core import scene as core_scene

SEED_MAX = 2**31 - 1
SAMPLER_DEFAULTS = core_scene.SamplerSettings()  # core's defaults are the add-on's defaults
FRAME_LIMIT = 1048574  # Blender's MAXFRAME


def _is_armature(_self, obj) -> bool:
    return obj.type == "ARMATURE"


def _is_curve(_self, obj) -> bool:
    return obj.type == "CURVE"


def _is_placement(_self, obj) -> bool:
    return obj.type in {"ARMATURE", "EMPTY"}


def _is_empty(_self, obj) -> bool:
    return obj.type == "EMPTY"


class FREEMOTION_PG_character(bpy.types.PropertyGroup):
    """One person of the scene; list order is generation order (person k sees persons 1..k-1)."""

    name: StringProperty(
        name="Name",
        description="Name of the character; a rig created for it gets this name",
        default="Character",
    )
    prompt: StringProperty(
        name="Prompt",
        description="What this character does, in plain English (for example: a person waves hello)",
        default="",
    )
    start_frame: IntProperty(
        name="Start Frame",
        description=(
            "Scene frame of this character's first key (characters are generated as if they start "
            "together: this only shifts the keys in time)"
        ),
        default=1,
        min=-FRAME_LIMIT,
        max=FRAME_LIMIT,
    )
    seconds: FloatProperty(
        name="Length",
        description=(
            f"Length of the generated motion in seconds ({core_scene.MIN_SECONDS:g}-"
            f"{core_scene.MAX_SECONDS:g} s; Generate refuses other lengths instead of changing them)"
        ),
        default=4.0,
        # Not clamped: a typed 60 s must be refused with a message, not silently become 10 s.
        min=0.0,
        max=3600.0,
        soft_min=core_scene.MIN_SECONDS,
        soft_max=core_scene.MAX_SECONDS,
        step=50,
        precision=1,
        subtype="TIME_ABSOLUTE",
        unit="TIME_ABSOLUTE",
    )
    target: PointerProperty(
        name="Armature",
        description="Armature to key; leave empty to create a new FreeMotion rig for this character",
        type=bpy.types.Object,
        poll=_is_armature,
    )
    bone_map_file: StringProperty(
        name="Bone Map",
        description=(
            "Optional JSON bone map (canonical joint -> bone name) for an armature whose bone names "
            "are not recognised; empty: detect the rig from its bone names"
        ),
        default="",
        subtype="FILE_PATH",
    )
    path: PointerProperty(
        name="Path",
        description="Optional curve the character's pelvis follows over its length (start to end)",
        type=bpy.types.Object,
        poll=_is_curve,
    )
    waypoints: PointerProperty(
        name="Way-points",
        description=(
            "Optional empty whose location keys say where the character's hips must be and when "
            "(frames between keys are free); instead of a path curve"
        ),
        type=bpy.types.Object,
        poll=_is_empty,
    )
    placement: PointerProperty(
        name="Start At",
        description=(
            "Optional armature or empty whose location and heading (its -Y axis) the character starts at; "
            "empty: the first character starts where its target armature stands (or at the origin facing "
            "-Y without one), later ones where the model puts them"
        ),
        type=bpy.types.Object,
        poll=_is_placement,
    )
    seed: IntProperty(
        name="Seed",
        description="Random seed of this character's motion; change it for another take of the same prompt",
        default=0,
        min=0,
        max=SEED_MAX,
    )


# Each sampler setting is declared once: the scene's own value here, and in the add-on
# preferences the default that new scenes start from (``sampler_properties("default_", …)``).
SAMPLER_SETTINGS = {
    "steps": (
        IntProperty,
        dict(
            name="Steps",
            description="Denoising steps per character: more is slower and usually a little cleaner",
            default=SAMPLER_DEFAULTS.steps,
            min=1,
            max=1000,
            soft_min=5,
            soft_max=200,
        ),
    ),
    "guidance_scale": (
        FloatProperty,
        dict(
            name="Guidance",
            description="Classifier-free guidance scale: how strongly the motion follows the prompt",
            default=SAMPLER_DEFAULTS.guidance_scale,
            min=0.0,
            max=20.0,
            soft_max=10.0,
            step=10,
            precision=2,
        ),
    ),
    "control_strength": (
        FloatProperty,
        dict(
            name="Path Strength",
            description="How strongly characters with a path curve are pulled onto it",
            default=SAMPLER_DEFAULTS.control_strength,
            min=0.0,
            max=10.0,
            soft_max=4.0,
            step=10,
            precision=2,
        ),
    ),
    "min_distance": (
        FloatProperty,
        dict(
            name="Personal Space",
            description=(
                "Distance kept between characters' hips, so no one stands inside another; "
                "0 lets the model place them freely"
            ),
            default=SAMPLER_DEFAULTS.min_distance,
            min=0.0,
            max=10.0,
            soft_max=2.0,
            step=5,
            precision=2,
            subtype="DISTANCE",
        ),
    ),
    "face_path": (
        BoolProperty,
        dict(
            name="Face Along Path",
            description=(
                "Characters with a path or way-points turn to face where they go while moving; off, "
                "their facing is the model's own"
            ),
            default=SAMPLER_DEFAULTS.face_path,
        ),
    ),
    "plant_feet": (
        BoolProperty,
        dict(
            name="Plant Feet",
            description="Hold a foot still while the motion says it is on the ground (no sliding feet)",
            default=SAMPLER_DEFAULTS.plant_feet,
        ),
    ),
}


def sampler_properties(prefix: str = "", note: str = "") -> dict:
    """The sampler settings as property annotations named ``prefix + name``; ``note`` is appended
    to every description."""
    return {
        prefix + name: kind(**{**options, "description": options["description"] + note})
        for name, (kind, options) in SAMPLER_SETTINGS.items()
    }


class FREEMOTION_PG_sampler(bpy.types.PropertyGroup):
    """Diffusion sampler settings (the defaults come from the add-on preferences)."""

    __annotations__ = sampler_properties()


class FREEMOTION_PG_scene(bpy.types.PropertyGroup):
    """Everything the FreeMotion panel edits for one scene."""

    characters: CollectionProperty(
        type=FREEMOTION_PG_character,
        name="Characters",
        description="The characters to generate, in generation order",
    )
    active_index: IntProperty(
        name="Active Character",
        description="Index of the character shown in the panel",
        default=0,
        min=0,
    )
    interaction: StringProperty(
        name="Interaction",
        description="Optional prompt shared by all characters, describing how they interact",
        default="",
    )
    sampler: PointerProperty(
        type=FREEMOTION_PG_sampler, name="Sampler", description="Diffusion sampler settings of this scene"
    )
    replace_last_take: BoolProperty(
        name="Replace Last Take",
        description=(
            "Delete the FreeMotion take each rig had before this run (if nothing else uses it) instead "
            "of keeping it with a fake user; your own actions are always kept"
        ),
        default=False,
    )


class FREEMOTION_PG_status(bpy.types.PropertyGroup):
    """Progress of the running generation, written on the main thread by the modal operator."""

    running: BoolProperty(name="Running", description="A generation is in progress", default=False)
    person: IntProperty(name="Character", description="Character being generated (from 1)", default=0, min=0)
    person_count: IntProperty(name="Characters", description="Characters in this run", default=0, min=0)
    step: IntProperty(name="Step", description="Denoising step of the current character", default=0, min=0)
    step_count: IntProperty(name="Steps", description="Denoising steps per character", default=0, min=0)
    message: StringProperty(name="Status", description="What the last or current run is doing", default="")
    is_error: BoolProperty(name="Failed", description="The last run ended with an error", default=False)

    def fraction(self) -> float:
        """Overall progress 0..1 across all characters."""
        if not self.person_count or not self.step_count:
            return 0.0
        done = (max(self.person, 1) - 1) * self.step_count + self.step
        return min(1.0, done / (self.person_count * self.step_count))


classes = (
    FREEMOTION_PG_character,
    FREEMOTION_PG_sampler,
    FREEMOTION_PG_scene,
    FREEMOTION_PG_status,
)


def register_properties() -> None:
    bpy.types.Scene.freemotion = PointerProperty(
        type=FREEMOTION_PG_scene,
        name="FreeMotion",
        description="FreeMotion characters and settings of this scene",
    )
    bpy.types.WindowManager.freemotion_status = PointerProperty(
        type=FREEMOTION_PG_status,
        name="FreeMotion Status",
        description="Progress of the running FreeMotion generation",
    )


def unregister_properties() -> None:
    del bpy.types.WindowManager.freemotion_status
    del bpy.types.Scene.freemotion
