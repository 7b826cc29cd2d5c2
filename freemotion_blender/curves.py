"""Paths for characters: a curve object (or a few keyed empties) -> model-space ground targets.

Model ground (x, z) of a Blender world point is (x_b, -y_b) (core.skeleton: Blender (x, y, z) =
model (x, -z, y)). A curve is evaluated as Blender draws it (Bezier, NURBS or poly splines, its
resolution, modifiers and the object's world transform) through the evaluated object's mesh,
walked along its edges from the first spline's start, and resampled evenly by ground arc length
over the character's frames, so the character is asked to keep a constant speed.
"""

from __future__ import annotations

import bpy
import numpy as np

from ._core import layout

MIN_LENGTH = 1e-4  # metres on the ground
JOIN = 0.01  # metres: chains meeting this close are one path (Array copies)
FAR = 1e7  # metres: a curve point beyond this is a typed infinity, not a place to walk to


def _to_ground(world: np.ndarray) -> np.ndarray:
    """Blender world points [N, 3] -> model ground (x, z) [N, 2]."""
    return np.stack([world[:, 0], -world[:, 1]], axis=-1)


def _walk(edges: np.ndarray, count: int) -> list[int]:
    """Vertex order along the first connected chain of a wire mesh (a loop is closed again)."""
    neighbours: list[list[int]] = [[] for _ in range(count)]
    for a, b in edges:
        neighbours[a].append(b)
        neighbours[b].append(a)
    connected = [v for v in range(count) if neighbours[v]]
    if not connected:
        return []
    start = connected[0]
    ends = [v for v in connected if len(neighbours[v]) == 1]
    if ends:
        # The chain holding vertex `start`: begin at that chain's lowest-numbered end.
        seen, stack = {start}, [start]
        while stack:
            for n in neighbours[stack.pop()]:
                if n not in seen:
                    seen.add(n)
                    stack.append(n)
        chain_ends = [v for v in ends if v in seen]
        if chain_ends:
            start = min(chain_ends)
    order, previous, current = [start], -1, start
    while True:
        nxt = [n for n in sorted(neighbours[current]) if n != previous]
        if not nxt:
            break
        step = nxt[0]
        if step == start:
            order.append(start)  # closed loop
            break
        if step in order:
            break
        order.append(step)
        previous, current = current, step
    return order


def _chained(order: list[int], edges: np.ndarray, co: np.ndarray) -> list[int]:
    """``order`` continued through every further chain that starts where the path so far ends
    (within ``JOIN`` metres): the copies of an Array modifier without merging are one path, while
    separate splines drawn apart stay separate (the first is followed)."""
    used = set(order)
    while order and order[-1] != order[0]:
        rest = [i for i in range(len(co)) if i not in used]
        if not rest:
            break
        keep = np.isin(edges, rest).all(axis=1)
        starts = sorted({int(v) for v in edges[keep].ravel()})
        near = [v for v in starts if np.linalg.norm(co[v] - co[order[-1]]) < JOIN]
        if not near:
            break
        remap = {v: i for i, v in enumerate(starts)}
        local = np.array([[remap[a], remap[b]] for a, b in edges[keep]], dtype=np.int64)
        chain = _walk_from(local, len(starts), remap[near[0]])
        nxt = [starts[i] for i in chain]
        used.update(nxt)
        order = order + nxt[1:]
    return order


def _walk_from(edges: np.ndarray, count: int, start: int) -> list[int]:
    neighbours: list[list[int]] = [[] for _ in range(count)]
    for a, b in edges:
        neighbours[a].append(b)
        neighbours[b].append(a)
    order, previous, current = [start], -1, start
    while True:
        nxt = [v for v in sorted(neighbours[current]) if v != previous and v not in order]
        if not nxt:
            break
        previous, current = current, nxt[0]
        order.append(current)
    return order


def curve_points(obj, depsgraph=None) -> np.ndarray:
    """World-space points [N, 3] along the curve object's first spline, in spline order."""
    if obj is None or getattr(obj, "type", None) != "CURVE":
        kind = getattr(obj, "type", type(obj).__name__)
        raise ValueError(
            f"'{getattr(obj, 'name', obj)}' is not a curve object ({kind}); draw a path with Add > Curve"
        )
    if len(obj.data.splines) == 0:
        raise ValueError(f"the curve '{obj.name}' has no splines; draw at least one")
    scene = bpy.context.scene
    if scene.objects.get(obj.name) != obj:
        raise ValueError(
            f"the curve '{obj.name}' is not in the scene '{scene.name}'; link it into this scene "
            "or pick one of its curves"
        )
    depsgraph = depsgraph or bpy.context.evaluated_depsgraph_get()
    curve = obj.data
    filled = curve.dimensions == "2D" and curve.fill_mode != "NONE"
    source = obj
    if curve.bevel_depth > 0 or curve.extrude > 0 or curve.bevel_object is not None or filled:
        # A bevelled or filled curve evaluates to a surface; walk a copy that is a plain wire.
        data = curve.copy()
        data.bevel_depth = data.extrude = 0.0
        data.bevel_object = None
        if filled:
            data.fill_mode = "NONE"
        source = obj.copy()
        source.data = data
        bpy.context.scene.collection.objects.link(source)
        depsgraph = bpy.context.evaluated_depsgraph_get()
    try:
        evaluated = source.evaluated_get(depsgraph)
        mesh = evaluated.to_mesh()
        try:
            n = len(mesh.vertices)
            co = np.empty(n * 3)
            mesh.vertices.foreach_get("co", co)
            edges = np.empty(len(mesh.edges) * 2, dtype=np.int64)
            mesh.edges.foreach_get("vertices", edges)
        finally:
            evaluated.to_mesh_clear()
        matrix = np.array(evaluated.matrix_world, dtype=np.float64)
    finally:
        if source is not obj:
            data = source.data
            bpy.data.objects.remove(source)
            bpy.data.curves.remove(data)
    world = co.reshape(n, 3) @ matrix[:3, :3].T + matrix[:3, 3] if n else co.reshape(0, 3)
    if not (np.isfinite(world).all() and (np.abs(world) < FAR).all()):
        # Blender stores an infinite coordinate as the largest float (3.4e38): finite, but no path.
        raise ValueError(
            f"the curve '{obj.name}' has points at infinity (farther than {FAR:.0e} m) or "
            "not-a-number coordinates"
        )
    order = _chained(_walk(edges.reshape(-1, 2), n), edges.reshape(-1, 2), co.reshape(n, 3))
    if len(order) < 2:
        raise ValueError(f"the curve '{obj.name}' has no points to follow (it needs at least two)")
    return world[order]


def resample_by_length(ground: np.ndarray, count: int) -> np.ndarray:
    """``count`` points evenly spaced by arc length along a polyline [N, 2], ends included."""
    segment = np.linalg.norm(np.diff(ground, axis=0), axis=-1)
    total = float(segment.sum())
    if not np.isfinite(total) or total < MIN_LENGTH:
        raise ValueError("the path has no length on the ground plane (a point, or straight up)")
    cumulative = np.concatenate([[0.0], np.cumsum(segment)])
    wanted = np.linspace(0.0, total, count) if count > 1 else np.zeros(1)
    return np.stack([np.interp(wanted, cumulative, ground[:, k]) for k in range(2)], axis=-1)


def sample_curve(obj, frame_count: int, depsgraph=None) -> np.ndarray:
    """[frame_count, 2] model-space pelvis ground targets (x, z) along the curve, start to end,
    evenly spaced by arc length. ValueError with a readable message for an unusable curve."""
    if frame_count < 1:
        raise ValueError(f"a path needs at least one frame, not {frame_count}")
    points = curve_points(obj, depsgraph)
    try:
        return resample_by_length(_to_ground(points), int(frame_count))
    except ValueError as exc:
        raise ValueError(f"the curve '{obj.name}': {exc}") from exc


def _key_frames(obj) -> list[float]:
    """Frames of the keys on the object's own animation (its assigned action slot)."""
    animation = obj.animation_data
    if animation is None or animation.action is None:
        return []
    from bpy_extras import anim_utils

    channelbag = anim_utils.action_get_channelbag_for_slot(animation.action, animation.action_slot)
    if channelbag is None:
        return []
    frames = set()
    for fcurve in channelbag.fcurves:
        if fcurve.data_path in {"location", "delta_location"}:
            frames.update(float(k.co[0]) for k in fcurve.keyframe_points)
    return sorted(frames)


def waypoints_from_empties(
    empties, fps: float, frame_start: int, frame_count: int | None = None
) -> np.ndarray:
    """[F, 2] model ground targets with NaN rows where the path is free: one way-point per
    location key of each empty, at that key's time (scene frames at ``fps`` from ``frame_start``
    mapped to model frames). F is ``frame_count`` or one past the last way-point."""
    scene = bpy.context.scene
    current = scene.frame_current, scene.frame_subframe
    points: list[tuple[int, np.ndarray]] = []
    try:
        for empty in empties:
            keys = _key_frames(empty)
            if not keys:
                raise ValueError(
                    f"the way-point '{empty.name}' has no location keys: key it where and when to be"
                )
            for frame in keys:
                index = int(round((frame - frame_start) / fps * layout.FPS))
                if index < 0 or (frame_count is not None and index >= frame_count):
                    continue
                whole = int(np.floor(frame))
                scene.frame_set(whole, subframe=frame - whole)
                world = np.array(empty.matrix_world.translation, dtype=np.float64)
                points.append((index, _to_ground(world[None])[0]))
    finally:
        scene.frame_set(current[0], subframe=current[1])
    if not points:
        raise ValueError("no way-point falls inside the character's frames")
    count = frame_count if frame_count is not None else max(i for i, _ in points) + 1
    out = np.full((count, 2), np.nan)
    for index, ground in points:
        out[index] = ground
    return out
