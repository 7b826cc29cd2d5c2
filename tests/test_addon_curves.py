"""Curves and empties as paths: arc-length sampling in world space, degenerate input refused."""

from __future__ import annotations

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from freemotion_blender import curves  # noqa: E402

pytestmark = [pytest.mark.bpy, pytest.mark.usefixtures("empty_scene")]


def curve_object(points, kind: str = "POLY", cyclic: bool = False, name: str = "Path"):
    data = bpy.data.curves.new(name, "CURVE")
    data.dimensions = "3D"
    if points is not None:
        spline = data.splines.new(kind)
        if kind == "BEZIER":
            spline.bezier_points.add(len(points) - 1)
            for p, co in zip(spline.bezier_points, points, strict=True):
                p.co = co
                p.handle_left_type = p.handle_right_type = "AUTO"
        else:
            spline.points.add(len(points) - 1)
            for p, co in zip(spline.points, points, strict=True):
                p.co = (*co, 1.0)
            if kind == "NURBS":
                spline.use_endpoint_u = True
                spline.order_u = 3
        spline.use_cyclic_u = cyclic
    obj = bpy.data.objects.new(name, data)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.update()
    return obj


def spacing(ground: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.diff(ground, axis=0), axis=-1)


def test_poly_line_is_sampled_evenly_by_arc_length():
    # An L: 3 m along +X then 1 m along +Y (Blender), unevenly split into points.
    obj = curve_object([(0, 0, 0), (0.5, 0, 0), (3, 0, 0), (3, 1, 0)])
    ground = curves.sample_curve(obj, 41)
    assert ground.shape == (41, 2)
    np.testing.assert_allclose(spacing(ground), 0.1, atol=1e-6)
    np.testing.assert_allclose(ground[0], [0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(ground[-1], [3.0, -1.0], atol=1e-6)  # model z = -Blender y
    np.testing.assert_allclose(ground[30], [3.0, 0.0], atol=1e-6)


def test_bezier_circle_follows_the_object_transform():
    bpy.ops.curve.primitive_bezier_circle_add(radius=2.0, location=(5.0, -3.0, 1.0))
    obj = bpy.context.object
    obj.scale = (1.5, 1.5, 1.5)
    bpy.context.view_layer.update()
    ground = curves.sample_curve(obj, 100)
    centre = np.array([5.0, 3.0])  # model (x, -y)
    radius = np.linalg.norm(ground - centre, axis=-1)
    np.testing.assert_allclose(radius, 3.0, rtol=0.01)
    steps = spacing(ground)
    assert steps.std() / steps.mean() < 0.02  # even spacing along a closed curve
    np.testing.assert_allclose(steps.sum(), 2 * math.pi * 3.0, rtol=0.01)
    np.testing.assert_allclose(ground[0], ground[-1], atol=1e-6)  # closed: ends where it started


def test_nurbs_and_bevelled_curves_are_paths_too():
    obj = curve_object([(0, 0, 0), (1, 2, 0), (2, 0, 0), (3, 2, 0)], kind="NURBS")
    obj.data.bevel_depth = 0.1  # a thick tube must still give its centre line
    bpy.context.view_layer.update()
    ground = curves.sample_curve(obj, 50)
    np.testing.assert_allclose(ground[0], [0.0, 0.0], atol=1e-5)
    np.testing.assert_allclose(ground[-1], [3.0, -2.0], atol=1e-5)
    np.testing.assert_allclose(spacing(ground), spacing(ground).mean(), rtol=0.03)
    assert (
        obj.data.bevel_depth == pytest.approx(0.1) and len(bpy.data.curves) == 1
    )  # the user's curve untouched


def test_parented_curve_is_evaluated_in_world_space():
    parent = bpy.data.objects.new("Parent", None)
    bpy.context.scene.collection.objects.link(parent)
    parent.location = (0.0, 10.0, 0.0)
    parent.rotation_euler = (0.0, 0.0, math.pi / 2)
    obj = curve_object([(0, 0, 0), (2, 0, 0)])
    obj.parent = parent
    bpy.context.view_layer.update()
    ground = curves.sample_curve(obj, 3)
    np.testing.assert_allclose(ground, [[0.0, -10.0], [0.0, -11.0], [0.0, -12.0]], atol=1e-6)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: curve_object(None), "no splines"),
        (lambda: curve_object([(1, 1, 0), (1, 1, 0), (1, 1, 0)]), "no length"),
        (lambda: curve_object([(0, 0, 0), (0, 0, 3)]), "no length"),  # straight up
        (lambda: curve_object([(0, 0, 0)]), "at least two"),
    ],
)
def test_degenerate_curves_raise(make, message):
    obj = make()
    with pytest.raises(ValueError, match=message):
        curves.sample_curve(obj, 30)


def test_array_modifier_copies_are_followed_end_to_end():
    obj = curve_object([(0, 0, 0), (1, 0, 0), (2, 0, 0)])
    array = obj.modifiers.new("Array", "ARRAY")
    array.count = 3  # relative offset 1: each copy starts where the last one ends
    bpy.context.view_layer.update()
    ground = curves.sample_curve(obj, 61)
    np.testing.assert_allclose(ground[0], [0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(ground[-1], [6.0, 0.0], atol=1e-5)
    assert np.allclose(spacing(ground), 0.1, atol=1e-5)
    # Two splines drawn apart are not joined: the first is the path.
    spline = obj.data.splines.new("POLY")
    spline.points.add(1)
    spline.points[0].co, spline.points[1].co = (0, 5, 0, 1), (1, 5, 0, 1)
    obj.modifiers.remove(array)
    bpy.context.view_layer.update()
    np.testing.assert_allclose(curves.sample_curve(obj, 3)[-1], [2.0, 0.0], atol=1e-6)


def _other_scenes_curve():
    obj = curve_object([(0, 0, 0), (2, 0, 0)], name="Elsewhere")
    other = bpy.data.scenes.new("Other")
    other.collection.objects.link(obj)
    bpy.context.scene.collection.objects.unlink(obj)
    return obj


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: curve_object([(0, 0, 0), (1e308 * 10, 0, 0)]), "points at infinity"),
        (_other_scenes_curve, "not in the scene 'Scene'"),
    ],
)
def test_curves_the_path_cannot_use_say_why(make, message):
    obj = make()
    with pytest.raises(ValueError, match=message):
        curves.sample_curve(obj, 30)


def test_non_curve_objects_raise():
    bpy.ops.mesh.primitive_cube_add()
    with pytest.raises(ValueError, match="not a curve"):
        curves.sample_curve(bpy.context.object, 30)
    with pytest.raises(ValueError, match="not a curve"):
        curves.sample_curve(None, 30)


def test_waypoints_from_keyed_empties():
    scene = bpy.context.scene
    a = bpy.data.objects.new("A", None)
    b = bpy.data.objects.new("B", None)
    for obj in (a, b):
        scene.collection.objects.link(obj)
    a.location = (1.0, 2.0, 0.0)
    a.keyframe_insert("location", frame=1)
    b.location = (4.0, -1.0, 0.0)
    b.keyframe_insert("location", frame=25)  # one second after the start at 24 fps
    b.location = (5.0, -1.0, 0.0)
    b.keyframe_insert("location", frame=49)
    scene.frame_set(7)
    path = curves.waypoints_from_empties([a, b], fps=24, frame_start=1)
    assert path.shape == (61, 2)
    np.testing.assert_allclose(path[0], [1.0, -2.0])
    np.testing.assert_allclose(path[30], [4.0, 1.0])
    np.testing.assert_allclose(path[60], [5.0, 1.0])
    assert np.isnan(path[1:30]).all() and np.isnan(path[31:60]).all()
    assert scene.frame_current == 7  # the scene's frame is restored
    with pytest.raises(ValueError, match="no location keys"):
        curves.waypoints_from_empties([bpy.data.objects.new("C", None)], fps=24, frame_start=1)
