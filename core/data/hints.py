"""Stage 3 samples: single people with a random spatial hint (which coordinates of which joint on
which frames are controlled; the values are the clip's own positions, read by the loss).

Following OmniControl (reference §3.2): one joint per sample among pelvis, feet, head and wrists,
on a random set of frames from one frame to all of them. Adapted to this add-on, where the control
is a pelvis path on the ground: the pelvis is drawn most often, and half of its hints leave the
height free. Half of the clips are also moved off their canonical start (any heading, up to
``max_offset`` metres away), because later people and paths that do not start at the origin must
be reachable; the text-only model never leaves the canonical start, so that is the hint's job.
"""

from __future__ import annotations

import numpy as np

from ..model.implicit import CONTROL_JOINTS, HINT_DIM
from ..motion import rigid
from ..rotations import y_rotation
from .cache import Cache
from .dataset import SingleMotionDataset

PELVIS_SHARE = 0.5  # of the samples; the other joints share the rest equally
GROUND_ONLY = 0.5  # of the pelvis hints: x and z only
ALL_FRAMES = 0.25  # of the samples: every frame controlled (a full path)


def random_hint_mask(rng: np.random.Generator, frames: int, joints=CONTROL_JOINTS) -> np.ndarray:
    """[frames, 66] bool: the controlled coordinates of one random joint on random frames."""
    others = [j for j in joints if j != 0]
    if 0 in joints and (not others or rng.random() < PELVIS_SHARE):
        joint = 0
    else:
        joint = int(others[int(rng.integers(len(others)))])
    axes = [0, 2] if joint == 0 and rng.random() < GROUND_ONLY else [0, 1, 2]
    if rng.random() < ALL_FRAMES:
        chosen = np.arange(frames)
    else:
        chosen = rng.choice(frames, size=int(rng.integers(1, frames + 1)), replace=False)
    mask = np.zeros((frames, HINT_DIM), bool)
    mask[np.ix_(chosen, [3 * joint + a for a in axes])] = True
    return mask


class HintMotionDataset(SingleMotionDataset):
    """Stage 3: a stage-1 sample plus "hint_mask" [T, 66]; ``place_fraction`` of them moved rigidly."""

    def __init__(
        self,
        cache: Cache,
        split: str = "train",
        seed: int = 0,
        place_fraction: float = 0.5,
        max_offset: float = 2.0,
        **kwargs,
    ):
        super().__init__(cache, split, seed=seed, **kwargs)
        self.place_fraction, self.max_offset = place_fraction, max_offset

    def __getitem__(self, i: int) -> dict:
        sample = super().__getitem__(i)
        feats = sample["motion"]
        if self.rng.random() < self.place_fraction:
            radius = self.max_offset * np.sqrt(self.rng.random())
            angle = self.rng.uniform(0, 2 * np.pi)
            offset = np.array([radius * np.cos(angle), 0.0, radius * np.sin(angle)])
            feats = rigid(feats, y_rotation(self.rng.uniform(0, 2 * np.pi)), offset)
        return {**sample, "motion": feats, "hint_mask": random_hint_mask(self.rng, len(feats))}
