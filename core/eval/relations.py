"""How two people relate, measured from their joints: facing each other, hands meeting, how far apart
they are, whether their bodies are inside each other.

The same figures are taken of real pairs (the dataset's synchronised two-person captures) so a
generated pair that stands apart, or dances back to front, shows beside what people do. Positions are
[F, 22, 3] in metres, Y up, 30 fps (core.skeleton), both people in one world frame.

* Facing each other: per frame, the angle between each one's facing (core.motion.facing, from the
  hips) and the ground direction to the other's pelvis; a frame counts when both are within
  ``FACING_DEG``.
* Hand contact: a hand of each within ``CONTACT_M`` of one another. The skeleton ends at the wrist;
  the hand's point is the palm, core.hand_contact.HAND_REACH of the forearm past the wrist (10 cm).
  Real salsa pairs: 25 % of frames by palms, 5 % by wrists.
* Distance: the pelvises' distance on the ground, its mean, least and percentiles.
* Inside each other: a frame counts when the capsule bodies of core.eval.metrics overlap by more
  than ``OVERLAP_TOLERANCE_M`` (a shallow overlap is a touch, which partners have).
"""

from __future__ import annotations

import numpy as np

from ..data.cache import Cache
from ..hand_contact import ARMS, faces_angle, palm
from ..motion import facing, positions_from_features
from ..skeleton import PELVIS
from .metrics import capsule_gap

FACING_DEG = 45.0
CONTACT_M = 0.15
CLOSE_M = 0.5
OVERLAP_TOLERANCE_M = 0.05


def _ground(v: np.ndarray) -> np.ndarray:
    out = np.asarray(v, dtype=np.float64).copy()
    out[..., 1] = 0.0
    return out


def hands(p: np.ndarray) -> np.ndarray:
    """Both palms [F, 2, 3] (core.hand_contact.palm)."""
    return np.stack([palm(p, ARMS["left"]), palm(p, ARMS["right"])], axis=1)


def hand_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per frame, the least distance between a hand of ``a`` and a hand of ``b``."""
    return np.linalg.norm(hands(a)[:, :, None] - hands(b)[:, None, :], axis=-1).min(axis=(1, 2))


def pelvis_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(_ground(a[:, PELVIS] - b[:, PELVIS]), axis=-1)


def relation(a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    """The figures of one pair over the frames both have."""
    n = min(len(a), len(b))
    if n < 1:
        raise ValueError("a pair needs at least one frame of each person")
    a, b = np.asarray(a, dtype=np.float64)[:n], np.asarray(b, dtype=np.float64)[:n]
    ab, ba = faces_angle(a, b), faces_angle(b, a)
    palms, dist = hand_distance(a, b), pelvis_distance(a, b)
    gap = capsule_gap(a, b)
    return {
        "facing_each_other": float(((ab <= FACING_DEG) & (ba <= FACING_DEG)).mean()),
        "a_faces_b_deg": float(np.median(ab)),
        "b_faces_a_deg": float(np.median(ba)),
        "facing_dot": float(np.median((facing(a) * facing(b)).sum(-1))),
        "hand_contact": float((palms <= CONTACT_M).mean()),
        "closest_hands_m": float(palms.min()),
        "distance_mean_m": float(dist.mean()),
        "distance_min_m": float(dist.min()),
        "distance_p10_m": float(np.percentile(dist, 10)),
        "distance_p50_m": float(np.percentile(dist, 50)),
        "distance_p90_m": float(np.percentile(dist, 90)),
        "within_0_5m": float((dist < CLOSE_M).mean()),
        "inside_each_other": float((gap < -OVERLAP_TOLERANCE_M).mean()),
        "deepest_overlap_m": float(max(0.0, -gap.min())),
        "frames": float(n),
    }


def pooled(rows: list[dict[str, float]]) -> dict[str, float]:
    """Frame-weighted means of several pairs' figures (least and deepest taken over all)."""
    if not rows:
        return {}
    w = np.array([r["frames"] for r in rows])
    out = {k: float(np.average([r[k] for r in rows], weights=w)) for k in rows[0] if k != "frames"}
    out["distance_min_m"] = min(r["distance_min_m"] for r in rows)
    out["closest_hands_m"] = min(r["closest_hands_m"] for r in rows)
    out["deepest_overlap_m"] = max(r["deepest_overlap_m"] for r in rows)
    out["frames"] = float(w.sum())
    return out


def real_pairs(cache: Cache, split: str | None = None) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Every real two-person capture of the cache (of ``split``, or all), whole: (id, a, b) with
    both people's positions in the first one's canonical frame."""
    out = []
    for c in cache.manifest.clips:
        if not c.is_pair or (split is not None and c.split != split):
            continue
        a = positions_from_features(cache.clip(c))
        b = positions_from_features(cache.clip(c, partner=True))
        out.append((c.id, a, b))
    return out


def reference(cache: Cache) -> dict:
    """The real pairs' figures: each pair, the test split's pairs and all of them pooled."""
    pairs = {c.id: c.split for c in cache.manifest.clips if c.is_pair}
    rows = {pid: relation(a, b) for pid, a, b in real_pairs(cache)}
    test = [r for pid, r in rows.items() if pairs[pid] == "test"]
    return {"pairs": rows, "test": pooled(test), "all": pooled(list(rows.values()))}


# The figures an evaluation row carries (core.eval.paper), of each scene's first two people
ROW_KEYS = {
    "facing_each_other": "facing_each_other",
    "hand_contact": "hand_contact",
    "pair_distance_m": "distance_mean_m",
    "pair_within_0_5m": "within_0_5m",
    "pair_inside": "inside_each_other",
}


def scene_relations(scenes: list[list[np.ndarray]]) -> dict[str, float]:
    """The first two people's relation pooled over scenes of two or more (empty for none)."""
    rows = [relation(people[0], people[1]) for people in scenes if len(people) >= 2]
    if not rows:
        return {}
    pool = pooled(rows)
    return {key: pool[name] for key, name in ROW_KEYS.items()}


SHOWN = (
    ("facing_each_other", "facing each other", "{:.0%}"),
    ("hand_contact", "hands within 15 cm", "{:.0%}"),
    ("distance_mean_m", "mean distance m", "{:.2f}"),
    ("distance_min_m", "least distance m", "{:.2f}"),
    ("within_0_5m", "within 0.5 m", "{:.0%}"),
    ("inside_each_other", "inside each other", "{:.0%}"),
    ("facing_dot", "facing dot", "{:+.2f}"),
)


def table(rows: dict[str, dict[str, float]]) -> list[str]:
    """A markdown table of named pairs' figures."""
    head = "| pair | " + " | ".join(label for _, label, _ in SHOWN) + " |"
    lines = [head, "|" + "---|" * (len(SHOWN) + 1)]
    for name, r in rows.items():
        lines.append(f"| {name} | " + " | ".join(fmt.format(r[k]) for k, _, fmt in SHOWN) + " |")
    return lines
