"""Rigs the add-on creates carry a mannequin that deforms with them, in the character's colour."""

from __future__ import annotations

import numpy as np
import pytest
from addon_harness import run_bpy

pytestmark = pytest.mark.bpy


BODY = """
import numpy as np
install(ZIP)
rig = sys.modules[EXTENSION_MODULE + ".rig"]
armature = rig.create_rig("Hero")
body = rig.add_body(armature, 1)
RESULT["parent"] = body.parent.name
RESULT["color"] = list(body.color)
RESULT["material"] = list(body.active_material.diffuse_color)
group = body.vertex_groups["left_elbow"].index
members = [v.index for v in body.data.vertices if any(g.group == group for g in v.groups)]

def elbow_vertices():
    depsgraph = bpy.context.evaluated_depsgraph_get()
    mesh = body.evaluated_get(depsgraph).to_mesh()
    world = np.array(body.matrix_world)
    co = np.array([list(mesh.vertices[i].co) + [1.0] for i in members]) @ world.T
    body.evaluated_get(depsgraph).to_mesh_clear()
    return co[:, :3]

bone = armature.pose.bones["left_elbow"]
matrix = lambda: np.array(armature.matrix_world @ bone.matrix)
rest_points, rest_matrix = elbow_vertices(), matrix()
armature.pose.bones["left_shoulder"].rotation_quaternion = (0.7071068, 0.7071068, 0.0, 0.0)
bpy.context.view_layer.update()
posed_points, posed_matrix = elbow_vertices(), matrix()
# Each vertex, carried by the bone's own motion from rest to pose, lands where the mesh put it.
delta = posed_matrix @ np.linalg.inv(rest_matrix)
carried = (np.c_[rest_points, np.ones(len(rest_points))] @ delta.T)[:, :3]
RESULT["moved"] = float(np.linalg.norm(posed_points - rest_points, axis=1).max())
RESULT["error"] = float(np.linalg.norm(posed_points - carried, axis=1).max())
"""


def test_the_body_follows_its_rig(extension_zip, tmp_path):
    r = run_bpy(f"ZIP = {str(extension_zip)!r}\n" + BODY, tmp_path)
    assert r["parent"] == "Hero"
    assert np.allclose(r["color"], r["material"]) and r["color"] != [1.0, 1.0, 1.0, 1.0]
    assert r["moved"] > 0.1  # the forearm swung with the shoulder
    assert r["error"] < 1e-4
