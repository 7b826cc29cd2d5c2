"""FBX takes as BVH files core can read, through Blender's own FBX importer and BVH exporter.

core reads a studio library's FBX files through a ``convert(src_fbx, tmp_dir) -> bvh_path``
callable (core.library); this module is the add-on's. bpy operators run on the main thread only,
so every FBX is converted here, on the main thread, before teaching starts on its worker thread
(:func:`convert_fbx`, one file per call, so a modal operator can convert one per timer tick).

Each file is imported into a collection of its own (object mode only), the animated armature
with the most bones is exported with Blender's BVH exporter, and then every datablock the import
made is removed and what it changed is put back (the scene's frame rate, which the importer sets
from the file, the current frame, the active collection and object, the selection).

Blender's BVH exporter writes the armature in its own space (the object's transform left out),
which for an FBX made in another program is that program's axes and units (Mixamo: Y up,
centimetres, with the conversion on the object). The written file is turned into what core's
rig presets read: the object's world transform per frame applied to the root joints, Blender's
Z-up world turned Y up (model axes: Blender (x, y, z) = model (x, -z, y)), in centimetres.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import bpy
import numpy as np

from ._core import load

CENTIMETRES = 100.0  # BVH lengths written per metre (what core's cm presets expect)
# Blender world (Z up, -Y forward) -> model axes (Y up, +Z forward): model (x, y, z) = (x, z, -y).
TO_MODEL = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
# bpy.data collections an import can add to (removed again afterwards); the others (screens,
# window managers, workspaces …) an importer never touches.
SKIPPED_DATA = {"window_managers", "screens", "workspaces", "libraries"}


class FBXError(ValueError):
    """An FBX file that cannot be read as a take (core lists it among the skipped files)."""


def fbx_files(root: Path) -> list[Path]:
    """The FBX files of a library, as core.library finds them (every sub-folder, any case)."""
    return sorted(p for p in Path(root).rglob("*") if p.is_file() and p.name.lower().endswith(".fbx"))


def missing_formats() -> list[str]:
    """The names of the bundled add-ons a conversion needs that are not enabled."""
    needed = {
        "FBX format": "IMPORT_SCENE_OT_fbx",
        "BioVision Motion Capture (BVH) format": "EXPORT_ANIM_OT_bvh",
    }
    return [name for name, operator in needed.items() if not hasattr(bpy.types, operator)]


def _id_collections():
    for name in dir(bpy.data):
        if name.startswith("_") or name in SKIPPED_DATA:
            continue
        value = getattr(bpy.data, name, None)
        if isinstance(value, bpy.types.bpy_prop_collection) and hasattr(value, "remove"):
            yield value


def _snapshot() -> set[int]:
    return {item.as_pointer() for collection in _id_collections() for item in collection}


def _remove_new(before: set[int]) -> None:
    new = [item for collection in _id_collections() for item in collection if item.as_pointer() not in before]
    if new:
        bpy.data.batch_remove(new)


def _take_armature(objects):
    """The imported armature whose motion is the take: an animated one, the one with most bones."""
    armatures = [o for o in objects if o.type == "ARMATURE"]
    animated = [o for o in armatures if o.animation_data is not None and o.animation_data.action is not None]
    if not animated:
        raise FBXError("it holds no animated armature" if armatures else "it holds no armature")
    return max(animated, key=lambda o: len(o.data.bones))


def convert_fbx(src: Path, out_dir: Path, name: str | None = None) -> Path:
    """Read ``src`` with Blender's FBX importer and write its take as ``out_dir/<name>.bvh``
    (Y up, centimetres, world space); raises :class:`FBXError` with the reason where it cannot.

    Runs in object mode, on the main thread. What the import changes is put back whatever
    happens: the datablocks it made are removed, and the scene's frame rate and current frame,
    the active collection, the active object and the selection are as they were."""
    src, out_dir = Path(src), Path(out_dir)
    out = out_dir / f"{name or src.stem}.bvh"
    context = bpy.context
    if context.mode != "OBJECT":
        raise FBXError("FBX files are read in Object Mode only")
    scene, view_layer = context.scene, context.view_layer
    kept = _Kept(scene, view_layer)
    before = _snapshot()
    try:
        holder = bpy.data.collections.new("FreeMotion FBX import")
        scene.collection.children.link(holder)
        view_layer.active_layer_collection = view_layer.layer_collection.children[holder.name]
        for obj in context.selected_objects:
            obj.select_set(False)
        try:
            result = bpy.ops.import_scene.fbx(filepath=str(src), use_anim=True)
        except RuntimeError as exc:  # the importer's own report, e.g. a version it cannot read
            raise FBXError(f"Blender's FBX importer could not read it ({_first_line(exc)})") from exc
        if result != {"FINISHED"}:
            raise FBXError("Blender's FBX importer could not read it")
        armature = _take_armature(holder.all_objects)
        first, last = (int(round(f)) for f in armature.animation_data.action.frame_range)
        if last <= first:
            raise FBXError("its animation has a single frame")
        with context.temp_override(object=armature, active_object=armature, selected_objects=[armature]):
            bpy.ops.export_anim.bvh(
                filepath=str(out),
                check_existing=False,
                frame_start=first,
                frame_end=last,
                rotate_mode="ZXY",
                root_transform_only=False,
            )
        worlds = []
        for frame in range(first, last + 1):
            scene.frame_set(frame)
            worlds.append(np.array(armature.matrix_world))
        to_model_axes(out, np.array(worlds))
        return out
    except Exception as exc:
        out.unlink(missing_ok=True)
        if isinstance(exc, FBXError):
            raise
        raise FBXError(f"it could not be converted ({type(exc).__name__}: {_first_line(exc)})") from exc
    finally:
        _remove_new(before)
        kept.restore()


class _Kept:
    """What an FBX import changes in the scene, to put back."""

    def __init__(self, scene, view_layer):
        self.scene, self.view_layer = scene, view_layer
        self.fps, self.fps_base = scene.render.fps, scene.render.fps_base
        self.frame, self.subframe = scene.frame_current, scene.frame_subframe
        self.collection = view_layer.active_layer_collection
        self.active = view_layer.objects.active
        self.selected = [o for o in view_layer.objects if o.select_get(view_layer=view_layer)]

    def restore(self) -> None:
        scene, view_layer = self.scene, self.view_layer
        scene.render.fps, scene.render.fps_base = self.fps, self.fps_base
        scene.frame_set(self.frame, subframe=self.subframe)
        with contextlib.suppress(ReferenceError, TypeError, ValueError):
            view_layer.active_layer_collection = self.collection
        for obj in view_layer.objects:
            obj.select_set(False)
        for obj in self.selected:
            with contextlib.suppress(ReferenceError, RuntimeError):
                obj.select_set(True, view_layer=view_layer)
        with contextlib.suppress(ReferenceError, RuntimeError):
            view_layer.objects.active = self.active


def to_model_axes(path: Path, worlds: np.ndarray) -> Path:
    """Rewrite the BVH at ``path`` (written in its armature's space) with the armature object's
    world matrices ``worlds`` [F, 4, 4] applied, in model axes and centimetres.

    A rigid motion and a uniform scale of a whole skeleton change only its roots' channels and
    the lengths: each root's position becomes the world point of it, its rotation the world
    rotation times its own, and every offset and non-root position scales with the object."""
    bvh = load("bvh")
    rotations = load("rotations")
    clip = bvh.read(path)
    F = clip.num_frames
    if len(worlds) != F:
        raise FBXError(f"the exported take has {F} frames for {len(worlds)} frames of the armature")
    linear = worlds[:, :3, :3]
    scales = np.linalg.norm(linear, axis=1)  # [F, 3] column norms: the object's scale per axis
    if not np.allclose(scales, scales[:1], rtol=1e-3) or np.ptp(scales[0]) > 1e-3 * scales[0].max():
        raise FBXError("its armature is scaled unevenly (or its scale is animated)")
    scale = float(scales[0].mean()) * CENTIMETRES
    u, _s, vt = np.linalg.svd(linear)
    rotation = TO_MODEL @ (u @ vt)  # [F, 3, 3]
    translation = (TO_MODEL @ worlds[:, :3, 3:])[..., 0] * CENTIMETRES  # [F, 3]

    motion = clip.motion.copy()
    starts = clip.channel_starts
    local = clip.local_rotations()  # [F, J, 3, 3]
    translations = clip.local_translations()  # [F, J, 3]
    for j, channels in enumerate(clip.channels):
        kinds = [c.lower() for c in channels]
        positions = [k for k, c in enumerate(kinds) if c.endswith("position")]
        if clip.parents[j] >= 0:
            for k in positions:
                motion[:, starts[j] + k] *= scale
            continue
        order = "".join(c[0] for c in kinds if c.endswith("rotation"))
        if len(positions) != 3 or sorted(order) != ["x", "y", "z"]:
            raise FBXError(f"the exported root joint {clip.names[j]} lacks position or rotation channels")
        world_positions = scale * np.einsum("fab,fb->fa", rotation, translations[:, j]) + translation
        for k in positions:
            motion[:, starts[j] + k] = world_positions[:, "xyz".index(kinds[k][0])]
        euler = rotations.matrix_to_euler(rotation @ local[:, j], order.upper())
        rotation_columns = [k for k, c in enumerate(kinds) if c.endswith("rotation")]
        for axis_index, k in enumerate(rotation_columns):
            motion[:, starts[j] + k] = euler[:, axis_index]
    offsets = clip.offsets * scale
    for j in np.flatnonzero(clip.parents < 0):
        offsets[j] = 0.0  # a root's position channels replace its offset
    converted = bvh.Clip(
        names=clip.names,
        parents=clip.parents,
        offsets=offsets,
        channels=clip.channels,
        end_sites={j: o * scale for j, o in clip.end_sites.items()},
        frame_time=clip.frame_time,
        motion=motion,
    )
    return bvh.write(path, converted)


def _first_line(exc: BaseException) -> str:
    lines = [line.strip() for line in str(exc).strip().splitlines() if line.strip()]
    return lines[-1] if lines else type(exc).__name__
