"""How clips are cut from the cache and put together, for training and evaluation alike: a random
crop of a clip, a real pair cropped on one window, and a synthetic pair (a crop of each clip in its
own canonical frame, the second person placed by the pair's heading and offset)."""

from __future__ import annotations

import numpy as np

from .. import layout
from ..motion import recanonicalize
from .cache import Cache, ClipEntry, SyntheticPair

MAX_FEATURE_FRAMES = layout.MAX_FRAMES - 1  # 299, the longest crop: a 10 s clip has one feature frame fewer


def crop(rng: np.random.Generator, frames: int, length: int, from_start: float = 0.0) -> slice:
    """A random window of ``length`` frames of a clip of ``frames`` (all of it when shorter);
    with probability ``from_start`` the window starts at the clip's first frame.

    Windows that start anywhere teach the model that a clip may begin in the middle of its action
    (a generated "a person bows" that starts bent over); a clip's first frame is where the
    recorded action begins."""
    if frames <= length:
        return slice(0, frames)
    if from_start > 0 and rng.random() < from_start:
        return slice(0, length)
    s = int(rng.integers(0, frames - length + 1))
    return slice(s, s + length)


def pick(rng: np.random.Generator, texts: list[str]) -> str:
    """A random one of ``texts`` ('' when there is none)."""
    return texts[int(rng.integers(len(texts)))] if texts else ""


def real_pair(cache: Cache, entry: ClipEntry, rng, max_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """A real pair's two people on one random window of at most ``max_frames``, in the frame they
    are stored in (the lead's)."""
    window = crop(rng, entry.frames, max_frames)
    return cache.clip(entry)[window], cache.clip(entry, partner=True)[window]


def synthetic_pair(
    cache: Cache, pair: SyntheticPair, a: ClipEntry, b: ClipEntry, frames: int, rng
) -> tuple[np.ndarray, np.ndarray]:
    """A synthetic pair's two people, ``frames`` long: a random crop of each clip in its own
    canonical frame, person 2 placed by the pair's heading and ground offset."""
    (fa,) = recanonicalize(cache.clip(a)[crop(rng, a.frames, frames)])
    (fb,) = recanonicalize(cache.clip(b)[crop(rng, b.frames, frames)])
    return fa, pair.place(fb)
