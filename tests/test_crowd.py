"""Crowd layouts: spacing kept, inside the region, facing as asked, standing on a mesh's top."""

from __future__ import annotations

import numpy as np
import pytest

from core.crowd import CrowdError, CrowdLayout, facings, positions, surface_points


def min_gap(p: np.ndarray) -> float:
    d = np.linalg.norm(p[:, None, :2] - p[None, :, :2], axis=-1)
    return float(d[~np.eye(len(p), dtype=bool)].min())


@pytest.mark.parametrize("region,size", [("circle", (4.0, 4.0)), ("rectangle", (12.0, 6.0))])
def test_a_scatter_keeps_its_spacing_inside_its_region(region, size):
    lay = CrowdLayout(24, "scatter", region, size, spacing=1.2, seed=3)
    p = positions(lay)
    assert p.shape == (24, 2) and min_gap(p) >= 1.2
    if region == "circle":
        assert np.linalg.norm(p, axis=-1).max() <= 4.0
    else:
        assert (np.abs(p) <= np.array(size) / 2).all()
    assert not np.allclose(p, positions(CrowdLayout(24, "scatter", region, size, 1.2, seed=4)))


def test_a_crowd_that_does_not_fit_is_refused_with_what_to_change():
    with pytest.raises(CrowdError, match="do not fit"):
        positions(CrowdLayout(50, "scatter", "circle", (2.0, 2.0), spacing=1.0))


@pytest.mark.parametrize("formation", ["grid", "ring", "line", "queue"])
def test_regular_formations_keep_their_spacing(formation):
    p = positions(CrowdLayout(12, formation, spacing=0.9))
    assert p.shape == (12, 2) and min_gap(p) >= 0.9 - 1e-9
    assert np.allclose(p.mean(0), 0.0, atol=1e-9) or formation == "ring"


def test_a_line_stands_abreast_and_a_queue_one_behind_another():
    forward = (1.0, 0.0)
    line = positions(CrowdLayout(5, "line", spacing=1.0, forward=forward))
    queue = positions(CrowdLayout(5, "queue", spacing=1.0, forward=forward))
    assert np.allclose(line[:, 0], 0.0) and np.ptp(line[:, 1]) == pytest.approx(4.0)
    assert np.allclose(queue[:, 1], 0.0) and queue[0, 0] == pytest.approx(2.0)  # the first in front


def test_facing_the_same_way_toward_a_point_or_at_random():
    p = positions(CrowdLayout(8, "ring", size=(3.0, 3.0)))
    same = facings(p, CrowdLayout(8, facing="same", forward=(0.0, 2.0)))
    assert np.allclose(same, [0.0, 1.0])
    inward = facings(p, CrowdLayout(8, facing="toward", toward=(0.0, 0.0)))
    assert np.allclose(inward, -p / np.linalg.norm(p, axis=-1, keepdims=True))
    rand = facings(p, CrowdLayout(8, facing="random", seed=1))
    assert np.allclose(np.linalg.norm(rand, axis=-1), 1.0) and np.ptp(rand[:, 0]) > 0.5


def box(lo, hi):
    """Triangles of an axis-aligned box's six faces (outward normals)."""
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    quads = [
        [(x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)],  # top
        [(x0, y0, z0), (x0, y1, z0), (x1, y1, z0), (x1, y0, z0)],  # bottom
        [(x0, y0, z0), (x1, y0, z0), (x1, y0, z1), (x0, y0, z1)],
        [(x1, y1, z0), (x0, y1, z0), (x0, y1, z1), (x1, y1, z1)],
        [(x0, y1, z0), (x0, y0, z0), (x0, y0, z1), (x0, y1, z1)],
        [(x1, y0, z0), (x1, y1, z0), (x1, y1, z1), (x1, y0, z1)],
    ]
    return np.array([t for q in quads for t in ((q[0], q[1], q[2]), (q[0], q[2], q[3]))], dtype=float)


def test_people_placed_on_a_mesh_stand_on_its_top_not_inside_it():
    # A 10 x 10 m floor with a 2 m high, 4 x 4 m block standing on it.
    floor = np.array([[(-5, -5, 0), (5, -5, 0), (5, 5, 0)], [(-5, -5, 0), (5, 5, 0), (-5, 5, 0)]], float)
    block = box((-2, -2, 0), (2, 2, 2))
    p = surface_points(np.concatenate([floor, block]), CrowdLayout(30, spacing=1.0, seed=2))
    assert p.shape == (30, 3) and min_gap(p) >= 1.0
    on_block = (np.abs(p[:, :2]) < 2).all(axis=1)
    assert on_block.any() and (~on_block).any()
    assert np.allclose(p[on_block, 2], 2.0) and np.allclose(p[~on_block, 2], 0.0)


def test_a_mesh_with_nothing_to_stand_on_is_refused():
    wall = np.array([[(0, 0, 0), (1, 0, 0), (1, 0, 1)]], float)
    with pytest.raises(CrowdError, match="upward"):
        surface_points(wall, CrowdLayout(3))
