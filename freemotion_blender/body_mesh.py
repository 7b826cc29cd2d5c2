"""A mannequin for the add-on's own rig: one capsule per bone, as arrays (numpy, no bpy).

An armature does not render; a crowd of bone octahedra does not read as people. Each bone gets a
low-poly capsule of a radius that suits its part of the body, rigidly skinned to that bone, so a
Workbench or Eevee render shows people and the mesh follows the rig exactly.
"""

from __future__ import annotations

import numpy as np

SIDES = 8
# Capsule radius (metres, for a body of 1.7 m; scaled with the rig's height) of each bone by name.
RADII = {
    "pelvis": 0.13,
    "spine1": 0.12,
    "spine2": 0.12,
    "spine3": 0.13,
    "neck": 0.05,
    "head": 0.095,
    "collar": 0.045,
    "shoulder": 0.048,
    "elbow": 0.04,
    "wrist": 0.035,
    "hip": 0.075,
    "knee": 0.055,
    "ankle": 0.045,
    "foot": 0.035,
}
REFERENCE_HEIGHT = 1.7


def radius_of(bone: str, height: float) -> float:
    part = bone.removeprefix("left_").removeprefix("right_")
    return RADII[part] * height / REFERENCE_HEIGHT


def capsule(head: np.ndarray, tail: np.ndarray, radius: float) -> tuple[np.ndarray, list[tuple[int, ...]]]:
    """Vertices [V, 3] and faces (quads and triangles) of a capsule around head -> tail."""
    head, tail = np.asarray(head, dtype=np.float64), np.asarray(tail, dtype=np.float64)
    axis = tail - head
    length = float(np.linalg.norm(axis))
    u = axis / length if length > 1e-9 else np.array([0.0, 0.0, 1.0])
    helper = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    a = np.cross(u, helper)
    a /= np.linalg.norm(a)
    b = np.cross(u, a)
    angles = np.arange(SIDES) * 2 * np.pi / SIDES
    circle = np.cos(angles)[:, None] * a + np.sin(angles)[:, None] * b  # [SIDES, 3]
    # Rings: a rounded end at each side of the bone (0.7 r, half a radius beyond), straight between.
    end = length + 0.5 * radius
    rings = [(-0.5 * radius, 0.7 * radius), (0.0, radius), (length, radius), (end, 0.7 * radius)]
    verts = [head + along * u + r * circle for along, r in rings]
    poles = [head - radius * u, head + (length + radius) * u]
    vertices = np.concatenate([*verts, np.array(poles)])
    faces: list[tuple[int, ...]] = []
    for ring in range(len(rings) - 1):
        for s in range(SIDES):
            n = (s + 1) % SIDES
            faces.append((ring * SIDES + s, ring * SIDES + n, (ring + 1) * SIDES + n, (ring + 1) * SIDES + s))
    first, last = len(rings) * SIDES, len(rings) * SIDES + 1
    top = (len(rings) - 1) * SIDES
    for s in range(SIDES):
        n = (s + 1) % SIDES
        faces.append((first, n, s))
        faces.append((last, top + s, top + n))
    return vertices, faces


def mannequin(
    names: list[str], heads: np.ndarray, tails: np.ndarray
) -> tuple[np.ndarray, list[tuple[int, ...]], np.ndarray]:
    """The whole body: vertices [V, 3], faces, and the bone index [V] each vertex follows."""
    heads, tails = np.asarray(heads, dtype=np.float64), np.asarray(tails, dtype=np.float64)
    points = np.concatenate([heads, tails])
    height = float(points[:, 2].max() - points[:, 2].min())
    vertices, faces, owner = [], [], []
    for j, name in enumerate(names):
        v, f = capsule(heads[j], tails[j], radius_of(name, height))
        start = sum(len(x) for x in vertices)
        vertices.append(v)
        faces.extend(tuple(i + start for i in face) for face in f)
        owner.append(np.full(len(v), j))
    return np.concatenate(vertices), faces, np.concatenate(owner)
