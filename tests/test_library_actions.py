"""The library-action measures (core.eval.library_actions): synthetic bodies that plainly do or do not do
each action, and the real CMU clips they were calibrated on."""

from __future__ import annotations

import numpy as np
import pytest

from core.eval import library_actions as la
from core.rotations import y_rotation
from core.skeleton import JOINT_INDEX, rest_pelvis_height, rest_positions
from tests.conftest import REPO

CACHE = REPO / "cache" / "dataset"
FRAMES = 120
T = np.arange(FRAMES) / 30.0
J = JOINT_INDEX
ARM = {side: (J[f"{side}_shoulder"], J[f"{side}_elbow"], J[f"{side}_wrist"]) for side in ("left", "right")}
UPPER, FORE = 0.2433, 0.2229  # the rest skeleton's arm bones


def standing(frames: int = FRAMES) -> np.ndarray:
    """The rest skeleton standing still, feet on the floor, arms hanging: [frames, 22, 3]."""
    pose = rest_positions()
    pose[:, 1] += rest_pelvis_height()
    for shoulder, elbow, wrist in ARM.values():
        pose[elbow] = pose[shoulder] - [0, UPPER, 0]
        pose[wrist] = pose[elbow] - [0, FORE, 0]
    return np.repeat(pose[None], frames, axis=0)


def place_arm(p: np.ndarray, side: str, wrist: np.ndarray) -> None:
    """Put the wrist where asked (per frame) and the elbow half way, for a plausible arm."""
    shoulder, elbow, w = ARM[side]
    p[:, w] = wrist
    p[:, elbow] = (p[:, shoulder] + wrist) / 2


def dribbling() -> np.ndarray:
    """The right hand bouncing 0.34 m at 1.2 Hz around pelvis height, a little in front."""
    p = standing()
    pelvis = p[:, J["pelvis"]]
    y = pelvis[:, 1] + 0.05 + 0.17 * np.sin(2 * np.pi * 1.2 * T)
    wrist = np.stack([pelvis[:, 0] - 0.25, y, pelvis[:, 2] + 0.2], axis=1)
    place_arm(p, "right", wrist)
    return p


def slashing(hz: float = 1.0) -> np.ndarray:
    """Feet 0.4 m apart; the straight right arm swings up and down in front (60 degrees up to 40 down:
    at 1 Hz about 2.5 m/s at the wrist mid-swing)."""
    p = standing()
    for side, dx in (("left", 0.13), ("right", -0.13)):
        for joint in (f"{side}_knee", f"{side}_ankle", f"{side}_foot"):
            p[:, J[joint], 0] += dx
    swing_arm(p, "right", hz)
    return p


def swing_arm(p: np.ndarray, side: str, hz: float, phase: float = 0.0) -> None:
    shoulder = p[:, J[f"{side}_shoulder"]]
    angle = np.radians(10 + 50 * np.sin(2 * np.pi * hz * T + phase))
    direction = np.stack([np.zeros(FRAMES), np.sin(angle), np.cos(angle)], axis=1)
    place_arm(p, side, shoulder + (UPPER + FORE) * direction)


def turned_out(degrees: float, frames: int = FRAMES) -> np.ndarray:
    """Standing with each foot turned ``degrees`` outwards (the left to +X, the right to -X)."""
    p = standing(frames)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        ankle, foot = J[f"{side}_ankle"], J[f"{side}_foot"]
        offset = p[:, foot] - p[:, ankle]
        p[:, foot] = p[:, ankle] + offset @ y_rotation(sign * np.radians(degrees)).T
    return p


def spin(p: np.ndarray, turns: float, seconds: float) -> np.ndarray:
    """``p`` turning about the pelvis's vertical axis, ``turns`` times over its first ``seconds``."""
    angle = 2 * np.pi * turns * np.clip(T[: len(p)] / seconds, 0, 1)
    centre = p[:, J["pelvis"]] * [1, 0, 1]
    rot = y_rotation(angle)  # [F, 3, 3]
    return np.einsum("fij,fkj->fki", rot, p - centre[:, None]) + centre[:, None]


def test_a_hand_bouncing_at_the_waist_is_dribbling_and_nothing_else():
    p = dribbling()
    m = la.measure("dribble", p)
    assert m["passed"] and m["hand"] == "right"
    assert m["swings"] >= 9 and 1.0 < m["bounces_per_s"] < 1.4
    assert not la.measure("swordplay", p)["passed"] and not la.measure("ballet", p)["passed"]


def test_standing_still_is_none_of_them():
    for action in la.ACTIONS:
        m = la.measure(action, standing())
        assert not m["passed"], (action, m)


def test_both_arms_swinging_is_not_dribbling():
    """Walking arms: both wrists go up and down as far, so neither is a dribbling hand."""
    p = dribbling()
    right = p[:, J["right_wrist"]]
    left = right * [-1, 1, 1]
    left[:, 1] = 2 * right[:, 1].mean() - right[:, 1]  # in antiphase
    place_arm(p, "left", left)
    assert not la.dribble(p)["passed"]


def test_a_hand_bouncing_above_the_shoulders_is_not_dribbling():
    p = dribbling()
    place_arm(p, "right", p[:, J["right_wrist"]] + [0, 0.6, 0])
    assert not la.dribble(p)["passed"]


def test_slashing_in_a_wide_stance_is_swordplay_and_nothing_else():
    p = slashing()
    m = la.measure("swordplay", p)
    assert m["passed"] and m["hand"] == "right" and m["other_strikes"] == 0
    assert m["strikes"] >= 4 and m["sweep_m"] > 0.5 and m["stance_m"] > 0.35
    assert not la.measure("dribble", p)["passed"] and not la.measure("ballet", p)["passed"]


def test_slashing_needs_the_feet_apart_no_spinning_and_one_sword_arm():
    narrow = slashing()
    narrow[:, [J["left_ankle"], J["left_foot"]], 0] = narrow[:, [J["right_ankle"], J["right_foot"]], 0]
    assert not la.swordplay(narrow)["passed"]
    assert not la.swordplay(spin(slashing(), 1.0, 1.0))["passed"]
    both = slashing()  # the left arm slashes out of phase, the hands apart: flailing, not a sword
    swing_arm(both, "left", 1.0, phase=2.0)
    assert not la.swordplay(both)["passed"]


def test_slow_arm_movements_are_not_strikes():
    slow = slashing(hz=0.5)  # the same swing at half the speed: about 1.3 m/s
    assert la.strikes(slow, "right") == 0
    assert not la.swordplay(slow)["passed"]


def test_turned_out_feet_are_ballet_and_everyday_feet_are_not():
    m = la.measure("ballet", turned_out(40))
    assert m["passed"] and m["turned_out"] and abs(m["turnout_deg"] - 40) < 1
    assert not la.measure("ballet", turned_out(10))["passed"]
    assert la.turnout(turned_out(-20)) == pytest.approx(-20, abs=1)  # pigeon-toed reads negative


def test_a_pirouette_on_one_leg_with_some_turnout_is_ballet_a_plain_spin_is_not():
    dancer = turned_out(15)
    for joint in ("right_ankle", "right_foot"):  # retire: the right foot up by the left knee
        dancer[:, J[joint], 1] += 0.35
    m = la.ballet(spin(dancer, 1.0, 0.8))
    assert m["passed"] and m["pirouette"] and not m["turned_out"]
    assert m["pirouette_deg"] == pytest.approx(360, abs=5)
    plain = la.ballet(spin(turned_out(15), 1.0, 0.8))  # both feet down: a salsa spin
    assert not plain["passed"] and plain["pirouette_deg"] == 0


def test_a_leg_raised_high_with_some_turnout_is_ballet():
    dancer = turned_out(15)
    for joint in ("left_knee", "left_ankle", "left_foot"):
        hip = dancer[:, J["left_hip"]]
        dancer[:, J[joint], 1] = 2 * hip[:, 1] - dancer[:, J[joint], 1]  # the leg straight up: a split
    m = la.ballet(dancer)
    assert m["passed"] and m["leg_raised"] and m["leg_raise_m"] > la.LEG_RAISE_M


def test_measure_dispatches_and_checks_its_input():
    p = dribbling()
    assert la.measure("dribble", p) == la.dribble(p)
    assert set(la.ACTIONS) == {"dribble", "swordplay", "ballet"}
    with pytest.raises(KeyError, match="unknown action"):
        la.measure("juggling", p)
    with pytest.raises(ValueError, match="22, 3"):
        la.measure("ballet", p[:, :21])
    for action in la.ACTIONS:  # short clips are measured, not refused
        assert la.measure(action, p[:2])["passed"] in (True, False)


# -- the real clips ------------------------------------------------------------------------------------

POSITIVE = {"dribble": ("cmu_006", 2, 15), "swordplay": ("cmu_002", 7, 9), "ballet": ("cmu_005", 2, 20)}
# Calibrated pass rates (module docstring): 28/30, 29/29, 75/84 crops; checked with a little slack.
MIN_POSITIVE = {"dribble": 0.9, "swordplay": 0.95, "ballet": 0.85}
NEGATIVE_GROUPS = (
    "dataset-2_walk_",
    "dataset-2_run_",
    "dataset-2_wave-right-hand_",
    "dataset-2_raise-up-both-hands_",
    "dataset-2_walk-turn-left_",
    "dataset-1_punch_",
    "dataset-1_kick_",
    "dataset-1_dance-short_",
    "dataset-1_bow_",
    "cmu_007_",
    "salsa_",
)
PER_GROUP = 25  # clips of each negative group


def crops(p: np.ndarray, n: int = FRAMES, stride: int = 30) -> list[np.ndarray]:
    """4 s crops every second; a clip of 4 s or less is one crop."""
    return [p] if len(p) <= n else [p[s : s + n] for s in range(0, len(p) - n + 1, stride)]


def target(clip_id: str) -> str | None:
    for action, (prefix, first, last) in POSITIVE.items():
        if clip_id.startswith(prefix + "_") and first <= int(clip_id[-2:]) <= last:
            return action
    return None


@pytest.fixture(scope="module")
def real_crops():
    """{action: positive crops} and {negative group: crops} from the dataset cache."""
    from core.data.cache import Cache
    from core.motion import positions_from_features

    if not (CACHE / "manifest.json").exists():
        pytest.skip("no dataset cache at cache/dataset (python -m core.tools.data build)")
    cache = Cache.load(CACHE)
    positive: dict[str, list] = {a: [] for a in POSITIVE}
    negative: dict[str, list] = {g: [] for g in NEGATIVE_GROUPS}
    clips = dict.fromkeys(NEGATIVE_GROUPS, 0)
    for entry in cache.manifest.clips:
        action = target(entry.id)
        group = next((g for g in NEGATIVE_GROUPS if entry.id.startswith(g)), None)
        if action is not None:
            positive[action] += crops(positions_from_features(cache.clip(entry)))
        elif group is not None and clips[group] < PER_GROUP:
            clips[group] += 1
            negative[group] += crops(positions_from_features(cache.clip(entry)))[:4]  # 4 per clip at most
    if not all(positive.values()):
        pytest.skip("the dataset cache lacks the CMU library clips")
    return positive, negative


@pytest.mark.slow
def test_real_library_clips_pass_and_other_clips_fail(real_crops):
    positive, negative = real_crops
    for action, min_share in MIN_POSITIVE.items():
        share = np.mean([la.measure(action, p)["passed"] for p in positive[action]])
        assert share >= min_share, (action, share)
        for other, ps in positive.items():  # the other library actions are not this one
            if other != action:
                assert np.mean([la.measure(action, p)["passed"] for p in ps]) <= 0.05, (action, other)
        passed = {g: [la.measure(action, p)["passed"] for p in ps] for g, ps in negative.items()}
        pooled = [x for v in passed.values() for x in v]
        assert len(pooled) > 250 and np.mean(pooled) <= 0.03, (action, {g: sum(v) for g, v in passed.items()})
        for group in ("dataset-2_walk_", "dataset-2_wave-right-hand_", "dataset-2_run_", "cmu_007_"):
            assert passed[group] and not any(passed[group]), (action, group)
