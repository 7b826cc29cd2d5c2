"""People who already move (mocap, a hand-keyed hero, an earlier take) as conditions of new ones.

FreeMotion's interaction module conditions a person on other people's motion wherever it came
from. A given person is joint positions [F, 22, 3] in the shared world frame (model space: Y up,
metres, 30 fps); generation reads them as the first condition people and keeps personal space
from them, and never changes them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import bvh, joint_maps, layout, motion
from .scene import PersonMotion


def positions_from_bvh(
    path: str | Path,
    skip_frames: int = 0,
    joint_map: joint_maps.JointMap | None = None,
    frame_time: float | None = None,
) -> np.ndarray:
    """Any BVH whose skeleton core.joint_maps recognises (or ``joint_map`` maps) -> [T, 22, 3]
    metres, Y up, 30 fps (resampled by time), placed as it is in its file; files of unknown unit
    are scaled to a standing height of ``joint_maps.DEFAULT_HEIGHT``. ``frame_time`` overrides the
    file's header; a file holding NaN or infinite values is refused (ValueError)."""
    path = Path(path)
    clip = bvh.read(path, frame_time=frame_time)
    if not np.isfinite(clip.motion).all():
        bad = int((~np.isfinite(clip.motion)).any(axis=1).sum())
        raise ValueError(f"{path.name}: {bad} frames hold NaN or infinite values")
    positions, names = joint_maps.source_positions(clip)
    pos = (joint_map or joint_maps.detect(clip)).model_positions(positions[skip_frames:], names)
    return motion.resample(pos, clip.fps, layout.FPS)


def as_motion(positions: np.ndarray, text: str = "") -> PersonMotion:
    """A given person as generation returns people, so that it can be keyed and written alike:
    its bone lengths fitted, its rotations solved, its contacts measured."""
    positions = np.asarray(positions, dtype=np.float64)
    offsets = motion.fit_offsets(positions)
    rotations = motion.inverse_kinematics(positions, offsets)
    contacts = motion.foot_contacts(positions)
    return PersonMotion(
        text=text,
        positions=motion.forward_kinematics(rotations, positions[:, 0], offsets),
        rotations=rotations,
        root_translation=positions[:, 0].copy(),
        contacts=np.concatenate([contacts, contacts[-1:]]),
        offsets=offsets,
        fps=layout.FPS,
    )
