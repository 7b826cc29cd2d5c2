"""Whether a motion shows a named gesture, measured on its joints ([F, 22, 3], metres, Y up).

The thresholds are what real Bandai-Namco clips of each action show (checked against the dataset
by the tests): a bow drops the head 0.14-0.35 m, a kick lifts an ankle 0.54 m above the other
knee, raised hands put the wrists 0.25-0.33 m above the shoulders.
"""

from __future__ import annotations

import numpy as np

from .skeleton import JOINT_INDEX

HEAD = JOINT_INDEX["head"]
WRIST = {"left": JOINT_INDEX["left_wrist"], "right": JOINT_INDEX["right_wrist"]}
SHOULDER = {"left": JOINT_INDEX["left_shoulder"], "right": JOINT_INDEX["right_shoulder"]}
ANKLE = {"left": JOINT_INDEX["left_ankle"], "right": JOINT_INDEX["right_ankle"]}
KNEE = {"left": JOINT_INDEX["left_knee"], "right": JOINT_INDEX["right_knee"]}

BOW_DROP_M = 0.12  # head drop of a bow
HANDS_UP_SHARE = 0.25  # of the frames, both wrists above the shoulders
WAVE_SHARE = 0.2  # of the frames, the waving wrist above its shoulder
OTHER_WRIST_SHARE = 0.05  # of the frames at most, the other wrist above its shoulder
WALK_M = 1.0  # ground travel of a walk over 4 s


def head_drop(p: np.ndarray) -> float:
    """How far the head goes below its height at the start (median of the first 10 frames)."""
    start = float(np.median(p[:10, HEAD, 1]))
    return start - float(p[:, HEAD, 1].min())


def kick_height(p: np.ndarray) -> float:
    """The highest an ankle gets above the other leg's knee (negative: never above it)."""
    right = p[:, ANKLE["right"], 1] - p[:, KNEE["left"], 1]
    left = p[:, ANKLE["left"], 1] - p[:, KNEE["right"], 1]
    return float(max(right.max(), left.max()))


def wrist_up_share(p: np.ndarray, side: str) -> float:
    """Share of frames with that wrist above its shoulder."""
    return float((p[:, WRIST[side], 1] > p[:, SHOULDER[side], 1]).mean())


def both_up_share(p: np.ndarray) -> float:
    up = [p[:, WRIST[s], 1] > p[:, SHOULDER[s], 1] for s in ("left", "right")]
    return float((up[0] & up[1]).mean())


def ground_travel(p: np.ndarray) -> float:
    return float(np.linalg.norm(p[-1, 0, [0, 2]] - p[0, 0, [0, 2]]))


def bows(p: np.ndarray) -> bool:
    return head_drop(p) >= BOW_DROP_M


def kicks(p: np.ndarray) -> bool:
    return kick_height(p) > 0.0


def raises_both_hands(p: np.ndarray) -> bool:
    return both_up_share(p) >= HANDS_UP_SHARE


def waves(p: np.ndarray, side: str) -> bool:
    """That wrist up for a fifth of the clip, the other one (almost) never."""
    other = "left" if side == "right" else "right"
    return wrist_up_share(p, side) >= WAVE_SHARE and wrist_up_share(p, other) <= OTHER_WRIST_SHARE
