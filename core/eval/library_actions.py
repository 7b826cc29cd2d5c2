"""Whether a motion is basketball dribbling, swordplay or ballet, judged from the body alone.

Each measure takes joint positions [F, 22, 3] (metres, Y up, 30 fps, the layout of core.skeleton) and
returns its figures with a boolean ``passed``. They are made for 4 s clips (120 frames), what the taught
actions are generated at; counts (bounces, strikes) are over the whole clip.

They were calibrated on the dataset cache: 4 s crops every 1 s of the CMU clips the motion library is cut
from (a clip shorter than 4 s is one crop), against every other clip of the cache as negatives
(Bandai-Namco walks, runs, waves, raised hands, bows, punches, kicks, its one dance, CMU walks and
playground clips, CMU salsa: 5908 crops).

Dribbling (cmu_006_02..15): one hand bounces up and down at waist height while the other stays still. The
real dribbling wrist swings 0.35-0.4 m (5th-95th percentile of its height) at about 1.1 bounces a second,
9-10 reversals in 4 s, its median height within 0.2 m of the pelvis, most of its motion vertical; walking
and running arms swing as far but forwards, and both of them. So: one wrist makes at least
``DRIBBLE_SWINGS`` reversals of ``DRIBBLE_SWING_M`` relative to the pelvis, its median height is within
``DRIBBLE_HEIGHT_M`` of the pelvis, at least ``DRIBBLE_VERTICAL_SHARE`` of its speed (squared, relative to
the pelvis) is vertical, and the other wrist's height varies at most ``DRIBBLE_OTHER_RATIO`` as much.
Passed by 28 of 30 real crops (93 %; the two that fail are the crossover-and-shoot clips 14 and 15, where
both hands work) and 5 of 5908 negatives (0.1 %: 3 crops of Bandai's dance, one dash, one walk-back).

Swordplay (cmu_002_07..09): strikes, a slashing arm, feet apart, no spinning. A strike is a peak of a
wrist's speed relative to the pelvis of at least ``STRIKE_SPEED`` m/s (peaks at least ``STRIKE_GAP``
frames apart) with the wrist at least ``STRIKE_REACH`` arm lengths from the chest's vertical axis (the arm
out, in any direction: a sword stance is side-on, so "in front of the hips" misses its strikes). Real
crops make 2-4 per 4 s with one hand (or both hands together on the hilt). Passed when one hand strikes
at least ``SWORD_STRIKES`` times, its height sweeps at least ``SWORD_SWEEP_M`` (2nd-98th percentile:
slashes arc, punches do not), the other hand makes no strike unless the wrists are held together (median
distance at most ``TWO_HANDED_M``), the ankles are a median ``SWORD_STANCE_M`` or more apart, and the body
never turns more than ``SWORD_MAX_TURN_DEG`` in a second (dancers' spins). Passed by 29 of 29 real crops
and 15 of 5908 negatives (0.3 %: 4 salsa, 5 CMU playground/"punches or strikes" crops, one Bandai dance,
one bye-bye); Bandai's two "slash" clips (a two-handed sword slash) pass in 4 of 22 crops, counted among
the negatives.

Ballet (cmu_005_02..20): turned-out feet, the dancer's stance, and what ballet does on it. A quarter of
the real crops are a dancer standing in position (first, fifth, pointe tendue) with nothing else to see;
their feet point ``TURNOUT_DEG`` or more outwards from the hips' facing (median over the clip of the less
turned-out foot: 30-47 degrees; everyday standing and walking 0-15, at most 24). Passed when that turnout
is at least ``TURNOUT_DEG``, or at least ``MOVE_TURNOUT_DEG`` with a leg raised (an ankle
``LEG_RAISE_M`` above the other knee: arabesque, attitude, jete) or a pirouette (``PIROUETTE_DEG`` of turn
within a second while one ankle is ``PIROUETTE_LIFT_M`` above the other). Passed by 75 of 84 real crops
(89 %; the misses are jetes and cartwheel-like turns whose feet point inwards in flight) and 21 of 5908
negatives (0.4 %: 3 crops of Bandai's spinning kick, 4 of its dance, 5 salsa, 3 CMU playground and
strike crops, 6 of the wide "giant" and "musical" stances of bye and walk-back).

The embedded base model fails all three: 4 s samples (20 DDIM steps, seeds 0-9) of "a person dribbles a
basketball", "a person plays basketball and dribbles forward", "a person does swordplay", "a person fights
with a sword", "a person dances ballet" and "a ballerina dances with pirouettes" pass none of the measures
(0 of 10 each), nor do "a person walks forward" and "a person waves with the right hand". Its samples for
the six stand nearly still (wrists at most 0.2-0.9 m/s relative to the pelvis, against 3-3.6 m/s in real
swordplay); its "swordplay" holds both hands together on a hilt and turns the feet out 13-19 degrees, but
never strikes.
"""

from __future__ import annotations

import numpy as np

from ..gestures import ANKLE, SHOULDER, WRIST, ground_travel, kick_height
from ..layout import FPS
from ..skeleton import JOINT_INDEX

PELVIS = JOINT_INDEX["pelvis"]
CHEST = JOINT_INDEX["spine3"]
HIP = {"left": JOINT_INDEX["left_hip"], "right": JOINT_INDEX["right_hip"]}
ELBOW = {"left": JOINT_INDEX["left_elbow"], "right": JOINT_INDEX["right_elbow"]}
FOOT = {"left": JOINT_INDEX["left_foot"], "right": JOINT_INDEX["right_foot"]}
SIDES = ("left", "right")
OTHER = {"left": "right", "right": "left"}

DRIBBLE_SWING_M = 0.15  # a reversal of the wrist's height (relative to the pelvis) counts past this
DRIBBLE_SWINGS = 5  # reversals: two and a half bounces
DRIBBLE_HEIGHT_M = (-0.15, 0.25)  # median wrist height relative to the pelvis
DRIBBLE_VERTICAL_SHARE = 0.4  # of the wrist's squared speed relative to the pelvis
DRIBBLE_OTHER_RATIO = 0.6  # the other wrist's height range against the dribbling one's

STRIKE_SPEED = 2.0  # m/s, wrist relative to the pelvis
STRIKE_GAP = 9  # frames between two strikes
STRIKE_REACH = 0.7  # arm lengths from the chest's vertical axis, horizontally
SWORD_STRIKES = 2
SWORD_SWEEP_M = 0.3
TWO_HANDED_M = 0.3
SWORD_STANCE_M = 0.3
SWORD_MAX_TURN_DEG = 150.0

TURNOUT_DEG = 25.0
MOVE_TURNOUT_DEG = 10.0
LEG_RAISE_M = 0.6
PIROUETTE_DEG = 270.0
PIROUETTE_LIFT_M = 0.25


def heading(p: np.ndarray) -> np.ndarray:
    """The hips' facing about +Y per frame, unwrapped (radians; 0 faces +Z, pi/2 faces +X)."""
    across = p[:, HIP["left"]] - p[:, HIP["right"]]
    return np.unwrap(np.arctan2(-across[:, 2], across[:, 0]))


def max_turn(p: np.ndarray, seconds: float = 1.0, lifted_m: float | None = None) -> float:
    """The most the hips turn within ``seconds`` (degrees); with ``lifted_m``, only in windows where one
    ankle gets that much above the other."""
    yaw = heading(p)
    w = min(int(round(seconds * FPS)), len(p) - 1)
    if w < 1:
        return 0.0
    turn = np.abs(yaw[w:] - yaw[:-w])
    if lifted_m is not None:
        lift = np.abs(p[:, ANKLE["left"], 1] - p[:, ANKLE["right"], 1])
        turn = turn[np.lib.stride_tricks.sliding_window_view(lift, w + 1).max(axis=1) >= lifted_m]
    return float(np.degrees(turn.max())) if turn.size else 0.0


def swings(x: np.ndarray, h: float) -> int:
    """Reversals of a signal: extrema it moves at least ``h`` away from again (a cycle is two)."""
    count, direction = 0, 0
    lo = hi = float(x[0])
    for v in map(float, x):
        if direction == 0:
            lo, hi = min(lo, v), max(hi, v)
            if hi - lo >= h:
                direction = 1 if v == hi else -1
        elif direction == 1:
            if v > hi:
                hi = v
            elif hi - v >= h:
                count, direction, lo = count + 1, -1, v
        elif v < lo:
            lo = v
        elif v - lo >= h:
            count, direction, hi = count + 1, 1, v
    return count


def arm_length(p: np.ndarray, side: str) -> float:
    upper = np.linalg.norm(p[:, ELBOW[side]] - p[:, SHOULDER[side]], axis=1)
    fore = np.linalg.norm(p[:, WRIST[side]] - p[:, ELBOW[side]], axis=1)
    return float(np.median(upper + fore))


def wrist_height(p: np.ndarray, side: str) -> np.ndarray:
    """The wrist's height above the pelvis per frame."""
    return p[:, WRIST[side], 1] - p[:, PELVIS, 1]


def spread(x: np.ndarray, q: float) -> float:
    """The ``q``-th to ``100 - q``-th percentile range."""
    return float(np.percentile(x, 100 - q) - np.percentile(x, q))


def strikes(p: np.ndarray, side: str) -> int:
    """Fast hand movements with the arm out: peaks of the wrist's speed relative to the pelvis of at least
    STRIKE_SPEED, STRIKE_GAP frames apart, the wrist STRIKE_REACH arm lengths from the chest's axis."""
    rel = p[:, WRIST[side]] - p[:, PELVIS]
    speed = np.linalg.norm(np.diff(rel, axis=0), axis=1) * FPS
    if len(speed) < 3:
        return 0
    inner = speed[1:-1]
    peaks = np.flatnonzero((inner >= speed[:-2]) & (inner >= speed[2:]) & (inner >= STRIKE_SPEED)) + 1
    chosen: list[int] = []
    for t in peaks[np.argsort(-speed[peaks], kind="stable")]:
        if all(abs(int(t) - u) >= STRIKE_GAP for u in chosen):
            chosen.append(int(t))
    reach = np.linalg.norm((p[:, WRIST[side]] - p[:, CHEST])[:, [0, 2]], axis=1) / arm_length(p, side)
    return sum(1 for t in chosen if reach[t] >= STRIKE_REACH)


def turnout(p: np.ndarray) -> float:
    """How far the feet point outwards from the hips' facing (degrees): the median over frames of the
    less turned-out foot. Positive is outwards (the left foot to the left, the right to the right)."""
    yaw = heading(p)
    facing = np.stack([np.sin(yaw), np.cos(yaw)], axis=1)  # (x, z)
    out = []
    for side, sign in (("left", 1.0), ("right", -1.0)):
        d = (p[:, FOOT[side]] - p[:, ANKLE[side]])[:, [0, 2]]
        cross = d[:, 0] * facing[:, 1] - d[:, 1] * facing[:, 0]
        out.append(sign * np.degrees(np.arctan2(cross, (d * facing).sum(axis=1))))
    return float(np.median(np.minimum(out[0], out[1])))


def _hand(p: np.ndarray, side: str) -> dict:
    height = wrist_height(p, side)
    v = np.diff(p[:, WRIST[side]] - p[:, PELVIS], axis=0)
    return {
        "swings": swings(height, DRIBBLE_SWING_M),
        "height": float(np.median(height)),
        "vertical_share": float((v[:, 1] ** 2).sum() / max(float((v**2).sum()), 1e-12)),
        "range": spread(height, 5),
    }


def dribble(p: np.ndarray) -> dict:
    """One wrist bouncing at waist height, mostly vertically, the other one quiet."""
    p = np.asarray(p, dtype=np.float64)
    hands = {s: _hand(p, s) for s in SIDES}
    passes = {}
    for s in SIDES:
        h = hands[s]
        passes[s] = (
            h["swings"] >= DRIBBLE_SWINGS
            and DRIBBLE_HEIGHT_M[0] <= h["height"] <= DRIBBLE_HEIGHT_M[1]
            and h["vertical_share"] >= DRIBBLE_VERTICAL_SHARE
            and hands[OTHER[s]]["range"] <= DRIBBLE_OTHER_RATIO * h["range"]
        )
    side = max(SIDES, key=lambda s: (passes[s], hands[s]["swings"], hands[s]["range"]))
    h, seconds = hands[side], max(len(p) - 1, 1) / FPS
    return {
        "hand": side,
        "swings": h["swings"],
        "bounces_per_s": h["swings"] / 2 / seconds,
        "wrist_height_m": h["height"],
        "vertical_share": h["vertical_share"],
        "wrist_range_m": h["range"],
        "other_range_m": hands[OTHER[side]]["range"],
        "passed": bool(passes[side]),
    }


def swordplay(p: np.ndarray) -> dict:
    """Repeated strikes of one arm (or both on one hilt) that sweep up and down, feet apart, no spins."""
    p = np.asarray(p, dtype=np.float64)
    count = {s: strikes(p, s) for s in SIDES}
    sweep = {s: spread(wrist_height(p, s), 2) for s in SIDES}
    apart = float(np.median(np.linalg.norm(p[:, WRIST["left"]] - p[:, WRIST["right"]], axis=1)))
    two_handed = apart <= TWO_HANDED_M
    stance = float(np.median(np.linalg.norm((p[:, ANKLE["left"]] - p[:, ANKLE["right"]])[:, [0, 2]], axis=1)))
    turn = max_turn(p)
    arm = {
        s: count[s] >= SWORD_STRIKES and sweep[s] >= SWORD_SWEEP_M and (count[OTHER[s]] == 0 or two_handed)
        for s in SIDES
    }
    side = max(SIDES, key=lambda s: (arm[s], count[s], sweep[s]))
    return {
        "hand": side,
        "strikes": count[side],
        "other_strikes": count[OTHER[side]],
        "sweep_m": sweep[side],
        "wrist_distance_m": apart,
        "two_handed": bool(two_handed),
        "stance_m": stance,
        "max_turn_deg": turn,
        "travel_m": ground_travel(p),
        "passed": bool(arm[side] and stance >= SWORD_STANCE_M and turn <= SWORD_MAX_TURN_DEG),
    }


def ballet(p: np.ndarray) -> dict:
    """Turned-out feet, alone or with a raised leg or a pirouette."""
    p = np.asarray(p, dtype=np.float64)
    out = turnout(p)
    leg = kick_height(p)
    spin = max_turn(p, lifted_m=PIROUETTE_LIFT_M)
    move = leg >= LEG_RAISE_M or spin >= PIROUETTE_DEG
    return {
        "turnout_deg": out,
        "leg_raise_m": leg,
        "pirouette_deg": spin,
        "turned_out": bool(out >= TURNOUT_DEG),
        "leg_raised": bool(leg >= LEG_RAISE_M),
        "pirouette": bool(spin >= PIROUETTE_DEG),
        "passed": bool(out >= TURNOUT_DEG or (out >= MOVE_TURNOUT_DEG and move)),
    }


ACTIONS = {"dribble": dribble, "swordplay": swordplay, "ballet": ballet}


def measure(action: str, positions: np.ndarray) -> dict:
    """The figures of ``action``'s measure on ``positions`` [F, 22, 3], with ``passed``."""
    if action not in ACTIONS:
        raise KeyError(f"unknown action {action!r}; known: {', '.join(ACTIONS)}")
    positions = np.asarray(positions)
    if positions.ndim != 3 or positions.shape[1:] != (22, 3) or len(positions) < 2:
        raise ValueError(f"positions must be [frames >= 2, 22, 3], not {list(positions.shape)}")
    return ACTIONS[action](positions)
