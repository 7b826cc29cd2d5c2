"""People stand on the floor, not above it.

The network's height channels drift: a generated salsa dancer hovers with both ankles 9-15 cm up
for seconds at a time, and one clip-wide shift (its typical frame on the floor) leaves it floating
for half the clip. Nobody leaves the ground for longer than a jump's flight, so over every window
of ``AIRBORNE_FRAMES`` some joint must touch the floor: each frame is lowered (or raised, where it
sank) by the lowest height over the window around it, smoothed so the body does not bob. Where
the representation's foot contacts say a foot is down, the body stands on the floor on that very
frame: the model's dancers hover 5 cm up on most frames while their contacts are on.
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

AIRBORNE_FRAMES = 21  # 0.7 s at 30 fps: longer than the flight of a high jump
SMOOTHING = 5.0  # frames (σ) over which the floor correction is spread
CONTACT = 0.5  # a contact channel above this: the foot is down
FOOT_LIFT = 0.02  # metres a down foot's lowest joint may be above the floor (a heel or toe lifting)


def smoothed(x: np.ndarray, sigma: float) -> np.ndarray:
    """``x`` [F, ...] blurred over frames (its first axis) by a Gaussian of ``sigma`` frames (the
    ends held)."""
    x = np.asarray(x)
    r = int(3 * sigma)
    kernel = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    padded = np.pad(x, [(r, r)] + [(0, 0)] * (x.ndim - 1), mode="edge")
    return sliding_window_view(padded, 2 * r + 1, axis=0) @ (kernel / kernel.sum())


def floor_offsets(positions: np.ndarray, contacts: np.ndarray | None = None) -> np.ndarray:
    """How far [F] each frame of ``positions`` [F, 22, 3] (Y up) is above the floor y = 0.

    With ``contacts`` [F, 4] (the representation's foot contacts, 0..1), a frame where a foot is
    down has its lowest joint at most ``FOOT_LIFT`` above the floor, and frames between such
    frames (a step, a jump's flight) follow the line between them; stretches of
    ``AIRBORNE_FRAMES`` or more with no contact, or no contacts at all, use the lowest height
    over the window around each frame. No frame is lowered through the floor."""
    lowest = np.asarray(positions)[..., 1].min(axis=1)
    if len(lowest) < 2:
        return lowest.copy()
    half = min(AIRBORNE_FRAMES // 2, len(lowest) - 1)
    padded = np.pad(lowest, half, mode="edge")
    support = sliding_window_view(padded, 2 * half + 1).min(axis=1)
    if contacts is not None:
        down = np.flatnonzero((np.asarray(contacts) > CONTACT).any(axis=1))
        if len(down):
            frames = np.arange(len(lowest))
            after = np.searchsorted(down, frames).clip(max=len(down) - 1)
            before = (after - 1).clip(min=0)
            gap = np.minimum(np.abs(down[after] - frames), np.abs(frames - down[before]))
            span = np.abs(down[after] - down[before])
            bridged = (gap == 0) | ((span < AIRBORNE_FRAMES) & (frames > down[0]) & (frames < down[-1]))
            line = np.interp(frames, down, lowest[down] - FOOT_LIFT)
            support = np.where(bridged, np.maximum(support, np.minimum(line, lowest)), support)
    return np.minimum(smoothed(support, SMOOTHING), lowest)


def grounded(positions: np.ndarray, contacts: np.ndarray | None = None) -> np.ndarray:
    """``positions`` [F, 22, 3] moved vertically, frame by frame, onto the floor y = 0 (see
    :func:`floor_offsets`)."""
    out = np.array(positions, dtype=np.float64, copy=True)
    out[..., 1] -= floor_offsets(out, contacts)[:, None]
    return out
