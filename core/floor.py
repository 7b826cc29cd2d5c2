"""People stand on the floor, not above it.

The network's height channels drift: a generated salsa dancer hovers with both ankles 9-15 cm up
for seconds at a time, and one clip-wide shift (its typical frame on the floor) leaves it floating
for half the clip. Nobody leaves the ground for longer than a jump's flight, so over every window
of ``AIRBORNE_FRAMES`` some joint must touch the floor: each frame is lowered (or raised, where it
sank) by the lowest height over the window around it, smoothed so the body does not bob.
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

AIRBORNE_FRAMES = 21  # 0.7 s at 30 fps: longer than the flight of a high jump
SMOOTHING = 5.0  # frames (σ) over which the floor correction is spread


def smoothed(x: np.ndarray, sigma: float) -> np.ndarray:
    """``x`` [F] blurred over frames by a Gaussian of ``sigma`` frames (the ends held)."""
    r = int(3 * sigma)
    kernel = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    return np.convolve(np.pad(x, r, mode="edge"), kernel / kernel.sum(), mode="valid")


def floor_offsets(positions: np.ndarray) -> np.ndarray:
    """How far [F] each frame of ``positions`` [F, 22, 3] (Y up) is above the floor y = 0."""
    lowest = np.asarray(positions)[..., 1].min(axis=1)
    if len(lowest) < 2:
        return lowest.copy()
    half = min(AIRBORNE_FRAMES // 2, len(lowest) - 1)
    padded = np.pad(lowest, half, mode="edge")
    support = sliding_window_view(padded, 2 * half + 1).min(axis=1)
    return smoothed(support, SMOOTHING)


def grounded(positions: np.ndarray) -> np.ndarray:
    """``positions`` [F, 22, 3] moved vertically, frame by frame, onto the floor y = 0."""
    out = np.array(positions, dtype=np.float64, copy=True)
    out[..., 1] -= floor_offsets(out)[:, None]
    return out
