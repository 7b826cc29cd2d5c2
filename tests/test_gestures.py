"""The gesture measures of core.tools.sanity, checked on the real clips they are meant to recognise."""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import pytest

from core import gestures
from tests.conftest import REPO

CACHE = REPO / "cache" / "dataset"


@pytest.fixture(scope="module")
def clips():
    from core.data.cache import Cache

    if not (CACHE / "manifest.json").exists():
        pytest.skip("no dataset cache (python -m core.tools.data build)")
    cache = Cache.load(CACHE)
    out = defaultdict(list)
    for entry in cache.manifest.clips:
        out[entry.content].append(cache.clip(entry)[:, :66].reshape(-1, 22, 3))
    return out


def share(clips, test) -> float:
    return float(np.mean([test(p) for p in clips]))


def test_real_gestures_are_recognised_and_told_apart(clips):
    assert share(clips["bow"], gestures.bows) >= 0.6  # real bows drop the head 0.04-0.35 m
    assert all(gestures.kicks(p) for p in clips["kick"])
    assert share(clips["raise-up-both-hands"], gestures.raises_both_hands) >= 0.8
    assert share(clips["wave-right-hand"], lambda p: gestures.waves(p, "right")) >= 0.8
    assert share(clips["wave-left-hand"], lambda p: gestures.waves(p, "left")) >= 0.8
    # ... and none of them is seen where it is not.
    for p in clips["walk"]:
        assert not (gestures.bows(p) or gestures.kicks(p) or gestures.raises_both_hands(p))
        assert gestures.ground_travel(p) > 0.5
    assert not any(gestures.waves(p, "left") for p in clips["wave-right-hand"])
    assert not any(gestures.raises_both_hands(p) for p in clips["wave-right-hand"])
    assert share(clips["raise-up-both-hands"], lambda p: gestures.waves(p, "right")) < 0.1
