"""Where the people of a crowd start and which way they face, before any motion is generated.

Pure geometry on the ground plane, in whatever 2D frame the caller uses (the add-on: Blender's
x, y): positions [N, 2] and unit facing directions [N, 2]. Formations keep a minimum spacing,
because people generated on top of each other are pushed apart by personal space only in the last
steps of sampling, which costs their motion realism.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

FORMATIONS = ("scatter", "grid", "ring", "line", "queue")
FACINGS = ("same", "toward", "random")
REGIONS = ("circle", "rectangle")
ATTEMPTS_PER_PERSON = 400  # darts thrown per person before a scatter is declared too tight


class CrowdError(ValueError):
    """A crowd that cannot be laid out as asked; the message says what to change."""


@dataclass
class CrowdLayout:
    """How to lay out ``count`` people: ``size`` is the circle's radius or the rectangle's
    (width, depth) in metres, centred on the origin; ``forward`` the direction "same" faces."""

    count: int
    formation: str = "scatter"
    region: str = "circle"
    size: tuple[float, float] = (4.0, 4.0)
    spacing: float = 1.0
    facing: str = "same"
    forward: tuple[float, float] = (0.0, -1.0)
    toward: tuple[float, float] = (0.0, 0.0)
    seed: int = 0

    def check(self) -> None:
        if isinstance(self.count, bool) or not isinstance(self.count, int | np.integer) or self.count < 1:
            raise CrowdError(f"A crowd needs a whole number of people, 1 or more, not {self.count!r}.")
        for name, value, options in (
            ("formation", self.formation, FORMATIONS),
            ("region", self.region, REGIONS),
            ("facing", self.facing, FACINGS),
        ):
            if value not in options:
                raise CrowdError(f"The crowd's {name} must be one of {', '.join(options)}, not {value!r}.")
        numbers = (*self.size, self.spacing, *self.forward, *self.toward)
        if not all(np.isfinite(v) for v in numbers):
            raise CrowdError("The crowd's size, spacing and directions must be finite numbers.")
        if min(self.size) <= 0 or self.spacing < 0:
            raise CrowdError("The crowd's area must be larger than 0 and its spacing 0 or more.")
        if math.hypot(*self.forward) < 1e-9:
            raise CrowdError("The crowd's forward direction must not be zero.")


def _inside(points: np.ndarray, lay: CrowdLayout) -> np.ndarray:
    if lay.region == "circle":
        return np.linalg.norm(points, axis=-1) <= lay.size[0]
    return (np.abs(points) <= np.array(lay.size) / 2).all(axis=-1)


def _draw(rng: np.random.Generator, n: int, lay: CrowdLayout) -> np.ndarray:
    if lay.region == "circle":
        r = lay.size[0] * np.sqrt(rng.random(n))
        a = rng.random(n) * 2 * math.pi
        return np.stack([r * np.cos(a), r * np.sin(a)], -1)
    return (rng.random((n, 2)) - 0.5) * np.array(lay.size)


def scatter(lay: CrowdLayout, rng: np.random.Generator, candidates=None) -> np.ndarray:
    """Dart throwing: random points of the region (or of ``candidates``' draws), each kept only if
    it is at least ``spacing`` from every point kept before."""
    draw = candidates or (lambda n: _draw(rng, n, lay))
    kept: list[np.ndarray] = []
    for _ in range(lay.count * ATTEMPTS_PER_PERSON // 64 + 1):
        for p in draw(64):
            if not kept or np.linalg.norm(np.array(kept)[:, :2] - p[:2], axis=-1).min() >= lay.spacing:
                kept.append(p)
                if len(kept) == lay.count:
                    return np.array(kept)
    raise CrowdError(
        f"{lay.count} people do not fit this area {lay.spacing:g} m apart (placed {len(kept)}): "
        "make the area larger, the spacing smaller or the crowd smaller."
    )


def _rows(count: int, spacing: float, columns: int) -> np.ndarray:
    k = np.arange(count)
    rows = math.ceil(count / columns)
    x = (k % columns - (columns - 1) / 2) * spacing
    y = (k // columns - (rows - 1) / 2) * spacing
    return np.stack([x, y], -1)


def _frame(forward: np.ndarray) -> np.ndarray:
    """[2, 2] rotation taking a layout's (right, forward) axes to the caller's frame."""
    f = forward / np.linalg.norm(forward)
    right = np.array([f[1], -f[0]])  # forward turned clockwise
    return np.stack([right, f], -1)


def positions(lay: CrowdLayout) -> np.ndarray:
    """[N, 2] start positions of the formation, centred on the origin."""
    lay.check()
    rng = np.random.default_rng(lay.seed)
    n, d = lay.count, max(lay.spacing, 1e-3)
    if lay.formation == "scatter":
        return scatter(lay, rng)
    if lay.formation == "ring":
        radius = max(lay.size[0] if lay.region == "circle" else min(lay.size) / 2, n * d / (2 * math.pi))
        a = np.arange(n) * 2 * math.pi / n
        return radius * np.stack([np.cos(a), np.sin(a)], -1)
    if lay.formation == "grid":
        aspect = lay.size[0] / lay.size[1] if lay.region == "rectangle" else 1.0
        local = _rows(n, d, max(1, round(math.sqrt(n * aspect))))
    elif lay.formation == "line":  # abreast: side by side, across the forward direction
        local = _rows(n, d, n)
    else:  # queue: one behind another along the forward direction, the first in front
        local = _rows(n, d, 1) * np.array([1.0, -1.0])
    return local @ _frame(np.array(lay.forward, dtype=np.float64)).T


def facings(points: np.ndarray, lay: CrowdLayout) -> np.ndarray:
    """[N, 2] unit directions each person faces at its start."""
    n = len(points)
    if lay.facing == "random":
        a = np.random.default_rng(lay.seed + 1).random(n) * 2 * math.pi
        return np.stack([np.cos(a), np.sin(a)], -1)
    forward = np.array(lay.forward, dtype=np.float64) / np.linalg.norm(lay.forward)
    if lay.facing == "same":
        return np.tile(forward, (n, 1))
    v = np.array(lay.toward, dtype=np.float64) - points[:, :2]
    r = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(r > 1e-6, v / np.maximum(r, 1e-6), forward)


def surface_points(triangles: np.ndarray, lay: CrowdLayout) -> np.ndarray:
    """[N, 3] start points on the upward faces of a mesh (triangles [M, 3, 3], z up), ``spacing``
    apart, each lifted to the topmost face above it so that nobody stands inside the mesh."""
    lay.check()
    tri = np.asarray(triangles, dtype=np.float64)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = np.linalg.norm(normal, axis=-1) / 2
    up = (normal[:, 2] > 0.5 * np.maximum(2 * area, 1e-12)) & (area > 1e-9)  # within 60° of up
    if not up.any():
        raise CrowdError("The mesh has no upward-facing surface to stand on.")
    tri, weights = tri[up], area[up] / area[up].sum()
    rng = np.random.default_rng(lay.seed)

    def draw(n: int) -> np.ndarray:
        pick = rng.choice(len(tri), size=n, p=weights)
        u, v = rng.random(n), rng.random(n)
        flip = u + v > 1
        u, v = np.where(flip, 1 - u, u), np.where(flip, 1 - v, v)
        t = tri[pick]
        p = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
        p[:, 2] = top_height(tri, p[:, :2], p[:, 2])
        return p

    return scatter(lay, rng, candidates=draw)


def top_height(triangles: np.ndarray, xy: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """The highest of ``triangles``' heights above each ground point ``xy`` [N, 2] (``floor``
    where no triangle covers it)."""
    a, b, c = (triangles[:, i, None, :] for i in range(3))  # [M, 1, 3]
    p = xy[None]
    v0, v1, v2 = (b - a)[..., :2], (c - a)[..., :2], p - a[..., :2]
    den = v0[..., 0] * v1[..., 1] - v1[..., 0] * v0[..., 1]
    ok = np.abs(den) > 1e-12
    den = np.where(ok, den, 1.0)
    s = (v2[..., 0] * v1[..., 1] - v1[..., 0] * v2[..., 1]) / den
    t = (v0[..., 0] * v2[..., 1] - v2[..., 0] * v0[..., 1]) / den
    covers = ok & (s >= -1e-9) & (t >= -1e-9) & (s + t <= 1 + 1e-9)
    z = a[..., 2] + s * (b - a)[..., 2] + t * (c - a)[..., 2]
    return np.where(covers, z, -np.inf).max(axis=0).clip(min=floor)


FEW = 4  # more unplaced people than this are spread out (unplaced_spots)
UNPLACED_SPACING = 1.5  # metres between the start points of a spread crowd


def unplaced_spots(count: int, seed: int, spacing: float = UNPLACED_SPACING) -> np.ndarray:
    """[count, 2] start points for people nobody placed, the first at the origin: a scatter as
    *Add Crowd* lays one out, in a circle sized for ``spacing`` between neighbours. Without it
    a scene of many unplaced people starts them all where the model starts a person (32 people,
    3 s: 26 of 496 pairs within 0.3 m for more than a tenth of the clip)."""
    radius = max(spacing, 0.75 * spacing * math.sqrt(count))
    lay = CrowdLayout(count, "scatter", "circle", (radius, radius), spacing, seed=seed)
    points = positions(lay)
    return points - points[0]
