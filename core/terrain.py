"""People walk on the ground under them, not only at the height they started on.

The model knows one flat floor. A character given a ground (a mesh in Blender: a stage, steps, a
hill) is lifted, frame by frame, by the height of that ground under its pelvis, so it climbs onto
a block it walks into and steps down from one it walks off. The lift is smoothed over a few frames
(a step up is taken, not teleported onto); the body is lifted rigidly, so nothing else changes.
"""

from __future__ import annotations

import numpy as np

from .floor import smoothed

SMOOTHING = 3.0  # frames (σ) over which a change of ground height is taken


def ground_lift(heights: np.ndarray, sigma: float = SMOOTHING) -> np.ndarray:
    """The lift [F] of a body whose pelvis is over ground ``heights`` [F] metres above its floor."""
    h = np.asarray(heights, dtype=np.float64)
    if h.ndim != 1 or not np.isfinite(h).all():
        raise ValueError(f"ground heights must be one finite number a frame, got shape {h.shape}")
    return smoothed(h, sigma) if len(h) > 1 and sigma > 0 else h.copy()
