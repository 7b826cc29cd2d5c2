"""A dataset cache in memory for the evaluation tests: single walkers, one real pair and one
synthetic pair of the first two walkers."""

from __future__ import annotations

import numpy as np

from core import motion
from core.data.cache import Cache, Manifest

PAIR_TEXTS = {
    "texts": ["the lead walks"],
    "partner_texts": ["the follower walks"],
    "interaction_texts": ["two people walk together"],
}


def cache_of(singles, pair, synthetic: dict, real_pair: bool = True, dtype=None) -> Cache:
    """``singles``: (features [T, 262], texts) of clips c0, c1, ...; ``pair``: the real pair's two
    people (clip p0, stored after the singles; in the features even when ``real_pair`` is off);
    ``synthetic``: the offset, heading and interaction texts of the synthetic pair c0+c1."""
    feats = [f for f, _ in singles] + list(pair)
    starts = np.cumsum([0] + [len(f) for f in feats])
    clips = [
        {"id": f"c{i}", "start": int(starts[i]), "frames": len(f), "texts": texts, "split": "test"}
        for i, (f, texts) in enumerate(singles)
    ]
    if real_pair:
        n = len(singles)
        p0 = {
            "id": "p0",
            "start": int(starts[n]),
            "frames": len(pair[0]),
            "partner_start": int(starts[n + 1]),
        }
        clips.append({**p0, **PAIR_TEXTS, "split": "test"})
    features = np.concatenate(feats).astype(dtype or feats[0].dtype)
    norm = motion.Normalizer(features.mean(0), features.std(0))
    manifest = {
        "version": 1,
        "clips": clips,
        "synthetic_pairs": [{"a": "c0", "b": "c1", "split": "test", **synthetic}],
    }
    return Cache(features, norm, Manifest.from_json(manifest))
