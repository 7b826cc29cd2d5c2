"""Small motion libraries made on the spot: BVH files of this project's skeleton whose bodies do
something simple (walk forward, raise the arms, sway), laid out as a studio keeps them."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from core import bvh, given, skeleton

FPS = 30


def body(kind: str, frames: int = 90, phase: float = 0.0) -> np.ndarray:
    """[frames, 22, 3] metres: the rest pose standing on the floor, walking forward (``walk``),
    raising both arms (``arms``) or swaying from side to side (``sway``)."""
    rest = skeleton.rest_positions()
    rest = rest - [0.0, rest[:, 1].min(), 0.0]
    t = np.arange(frames) / FPS
    pos = np.repeat(rest[None], frames, axis=0).astype(np.float64)
    if kind == "walk":
        pos[:, :, 2] += 1.2 * t[:, None]
        swing = 0.25 * np.sin(2 * np.pi * 1.6 * t + phase)
        for j, sign in ((7, 1), (10, 1), (8, -1), (11, -1)):  # ankles and feet swing
            pos[:, j, 2] += sign * swing
    elif kind == "arms":
        lift = 0.5 * (1 - np.cos(2 * np.pi * 0.5 * t + phase))
        for j in (18, 19, 20, 21):  # elbows, wrists
            pos[:, j, 1] += lift * (0.3 if j < 20 else 0.6)
    elif kind == "sway":
        pos[:, :, 0] += 0.15 * np.sin(2 * np.pi * 0.8 * t + phase)[:, None]
    else:
        raise ValueError(kind)
    return pos


def write_take(path: Path, positions: np.ndarray) -> Path:
    m = given.as_motion(positions)
    clip = bvh.canonical_clip(m.rotations, m.root_translation, m.offsets, fps=FPS)
    path.parent.mkdir(parents=True, exist_ok=True)
    return bvh.write(path, clip)


def make_library(root: Path, per_action: int = 2, frames: int = 90) -> Path:
    """``root/Arms_Up/Arms_Up_01.bvh`` … and ``root/Sway/sway_01.bvh`` …"""
    for k in range(per_action):
        write_take(root / "Arms_Up" / f"Arms_Up_{k + 1:02d}.bvh", body("arms", frames, k * 0.3))
        write_take(root / "Sway" / f"sway_{k + 1:02d}.bvh", body("sway", frames, k * 0.5))
    return root
