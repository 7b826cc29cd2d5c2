"""Actions in sequence: a person does one thing, then the next, past the model's 10 s.

Each next action is sampled as a clip of its own that begins with the last ``OVERLAP`` frames of
the motion so far, held exactly by inpainting (the sampler's clean estimate is replaced on those
frames at every step), so the model continues the motion instead of starting anew. Every clip is
sampled in the canonical frame of its own first frame, as the model was trained: the first earlier
person's window when there is one (as in the training pairs), else the person's own overlap.
"""

from __future__ import annotations

import numpy as np
import torch

from . import layout, motion
from .rotations import heading_of, y_rotation
from .scene import SEQUENCE_OVERLAP

OVERLAP = SEQUENCE_OVERLAP  # frames (2/3 s) of the motion so far that a next action starts from
BLEND = 20  # frames after the overlap over which the body eases from its held pose into the new action
# The longest pair crop stage 2 trains the interaction module on (`--max-frames 200`; the synthetic
# pairs are mostly shorter still, as long as the shorter of two clips). Asked for more, it
# extrapolates: a later person walking beside the first one sprinted off at 8 m/s after 6-7 s.
PAIR_FRAMES = 200


def pieces(frames: int, longest: int = PAIR_FRAMES) -> list[int]:
    """New frames of each clip in which a person with conditions and ``frames`` frames is sampled:
    the fewest clips of at most ``longest`` frames, each after the first also holding the
    ``OVERLAP`` frames before it, all of one length (within a frame)."""
    if frames <= longest:
        return [frames]
    n = -(-(frames - longest) // (longest - OVERLAP))  # continuations needed
    base, extra = divmod(frames + n * OVERLAP, n + 1)  # clip lengths, overlaps included
    clips = [base + (i < extra) for i in range(n + 1)]
    return [clips[0]] + [c - OVERLAP for c in clips[1:]]


def windows(people: list[np.ndarray], start: int, frames: int) -> list[np.ndarray]:
    """Each person's features over frames [start, start + frames), those who exist then."""
    return [p[start : start + frames] for p in people if len(p) > start]


def inpaint_hook(prefix: torch.Tensor):
    """An x0 hook that holds the first frames of every sample at ``prefix`` [n, 262] (normalised)."""
    n = len(prefix)

    def hook(x0: torch.Tensor, step: int, t: int) -> torch.Tensor:
        x0 = x0.clone()
        x0[:, :n] = prefix.to(x0)
        return x0

    return hook


def ease_in(clip: np.ndarray, move_pelvis: bool = True) -> np.ndarray:
    """``clip`` with its first ``BLEND`` frames after the overlap eased from the overlap's last pose
    into the new action's (the pose relative to the pelvis and its heading, smoothstep weights),
    and its pelvis from the overlap's ground velocity into the new one's unless ``move_pelvis`` is
    off: a clip that follows a drawn path is on it already, and moving it would leave it.

    Holding the overlap does not make the network agree with it everywhere: a wave may start with
    the arm already up, a half-metre jump of the wrist in one frame; and the sample's ground
    position is its own, so an action that stands still would start back near the canonical
    origin although the overlap walked away from it."""
    T = len(clip)
    end = min(T, OVERLAP + BLEND)
    pos = clip[:, layout.POSITIONS].reshape(T, -1, 3).copy()
    heading = heading_of(motion.facing(pos))
    last = OVERLAP - 1
    held = (pos[last] - pos[last, :1]) @ y_rotation(heading[last])  # the held pose, body frame
    frames = np.arange(OVERLAP, end)
    w = (frames - last) / (end - last)
    w = (w * w * (3 - 2 * w))[:, None, None]  # smoothstep: no kink where the ease starts or ends
    turn = np.remainder(heading[frames] - heading[last] + np.pi, 2 * np.pi) - np.pi
    h = heading[last] + w[:, 0, 0] * turn
    own = np.einsum("tjk,tkl->tjl", pos[frames] - pos[frames, :1], y_rotation(heading[frames]))
    rel = (1 - w) * held + w * own
    # The pelvis, too, eases from the overlap's ground velocity into the new action's, and the
    # frames after the ease follow on from where it ends.
    if move_pelvis:
        pelvis = pos[:, 0].copy()
        step = np.diff(pos[last:, 0], axis=0)  # [T - last - 1, 3], step into frame last + 1 + i
        carried = np.concatenate([pelvis[last : last + 1] - pelvis[last - 1 : last]] * len(frames))
        n = len(frames)
        step[:n, [0, 2]] = (1 - w[:, 0]) * carried[:, [0, 2]] + w[:, 0] * step[:n, [0, 2]]
        pelvis[last + 1 :, [0, 2]] = pelvis[last, [0, 2]] + np.cumsum(step[:, [0, 2]], axis=0)
        moved = pelvis[:, None] - pos[:, :1]
        pos[last + 1 :] += moved[last + 1 :]
    # And its height from where the overlap's last step would have taken it: a new clip may start
    # higher or lower than the held frames end (a salsa follower's pelvis 7-20 cm lower in the
    # frame after the seam), which would drop or lift the whole body in one frame.
    pelvis_y = pos[:, 0, 1]
    if len(frames):
        gap = 2 * pelvis_y[last] - pelvis_y[last - 1] - pelvis_y[OVERLAP]
        pos[frames, :, 1] += (1 - w[:, :, 0]) * gap
    pos[frames] = pos[frames, :1] + np.einsum("tjk,tlk->tjl", rel, y_rotation(h))
    out = clip.copy()
    out[:, layout.POSITIONS] = pos.reshape(T, -1)
    vel = out[:, layout.VELOCITIES].reshape(T, -1, 3)
    vel[last : end - 1] = pos[last + 1 : end] - pos[last : end - 1]
    out[:, layout.VELOCITIES] = vel.reshape(T, -1)
    # Feet are down where the eased motion has them slow and low, not where the new action's own
    # (a standing wave: both feet down) says: planting them while the pelvis still walks on would
    # wrench the legs.
    contacts = motion.foot_contacts(pos[last : min(T, end + 1)])
    out[last : last + len(contacts), layout.CONTACTS] = contacts
    return out
