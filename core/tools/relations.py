"""``python -m core.tools.relations``: how generated people relate, beside real pairs.

    python -m core.tools.relations [--checkpoint FILE] [--seeds 5] [--steps N | --quality] [--json out.json]
        [--scenes salsa greeting ...] [--threads N]

Each scene of ``SCENES`` (a salsa, a greeting, a conversation, an argument, a handshake, a hug, the
README's three people, 32 unplaced people) is generated over ``--seeds`` seeds with the product's
defaults, and every pair of it measured by core.eval.relations: facing each other, hands meeting,
pelvis distances, bodies inside each other; beside them the same figures of every real pair the
dataset cache holds (``--cache``). Each scene has its goals (``GOALS``); a scene passes when its
pooled figures meet them, and every body its whole-body bounds (core.tools.body_check's: fastest
pelvis and joint, bone lengths, feet on the floor).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import gestures, integrity
from ..data.cache import Cache
from ..eval import relations
from ..generate import Generator, default_checkpoint
from ..layout import FPS
from ..scene import PersonSpec, SamplerSettings, SceneRequest
from ..skeleton import PELVIS
from . import body_check


@dataclass(frozen=True)
class Scene:
    texts: tuple[str, ...]
    interaction: str
    seconds: float
    partners: bool = True  # the texts say the first two interact with each other


SCENES = {
    "salsa": Scene(
        ("the lead dances salsa", "the follower dances salsa"), "two people dance salsa together", 10
    ),
    "greeting": Scene(("a person waves hello", "a person waves back"), "two people greet each other", 4),
    "conversation": Scene(("a man talks", "a woman listens"), "two people have a conversation", 6),
    "argument": Scene(("a man argues angrily", "a woman argues back"), "two people have an argument", 6),
    "shake hands": Scene(("a man shakes hands", "a woman shakes his hand"), "two people shake hands", 4),
    "hug": Scene(("a person hugs their friend", "a person hugs back"), "two people hug each other", 4),
    "readme": Scene(
        ("a person waves with the right hand", "a person walks up to them", "a person bows"),
        "people greet each other",
        4,
        partners=False,
    ),
    "crowd of 32": Scene(
        tuple(("a person walks forward", "a person waves")[i % 2] for i in range(32)), "", 3, False
    ),
}  # fmt: skip

# Per scene: (figure, lowest, highest) on the pooled figures of the first two people (all pairs for
# the crowd and the README scene).
GOALS = {
    "salsa": [("facing_each_other", 0.35, 1), ("hand_contact", 0.10, 1), ("distance_mean_m", 0.6, 1.0),
              ("inside_each_other", 0, 0.0)],
    "greeting": [("facing_each_other", 0.6, 1), ("distance_mean_m", 0.8, 1.6)],
    "conversation": [("facing_each_other", 0.6, 1), ("distance_mean_m", 0.8, 1.6)],
    "argument": [("facing_each_other", 0.6, 1), ("distance_mean_m", 0.8, 1.6)],
    "shake hands": [("hand_contact", 0.15, 1)],
    "hug": [("within_0_5m", 0.25, 1)],
    "readme": [("distance_min_m", 0.8, np.inf)],
    "crowd of 32": [("overlapping_pairs", 0, 0)],
}  # fmt: skip
OVERLAP_M = 0.3  # a crowd's pair is overlapping when this close for more than a tenth of the clip
MAX_PELVIS_SPEED = 6.0  # m/s
BONE_CM = 1.0  # mean bone length off the skeleton's (everyone is re-posed on it: core.proportions)


def pelvis_speed(p: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(p[:, PELVIS, [0, 2]], axis=0), axis=-1).max() * FPS)


def measure_scene(gen: Generator, name: str, scene: Scene, seeds: int, base: SamplerSettings) -> dict:
    """Pooled figures of the scene's pairs over seeds, per seed rows and its goals."""
    per_seed, first_pairs, all_pairs, extra = [], [], [], {"bows": 0, "overlapping_pairs": 0, "fastest": 0.0}
    extra.update(fastest_joint=0.0, bone_deviation_cm=0.0, floor_gap_cm=0.0)
    frames = int(round(scene.seconds * FPS))
    for seed in range(seeds):
        people = [PersonSpec(t, frames) for t in scene.texts]
        out = gen.generate(SceneRequest(people, scene.interaction, dataclasses.replace(base, seed=seed)))
        pos = [p.positions for p in out]
        extra["fastest"] = max(extra["fastest"], *(pelvis_speed(p) for p in pos))
        extra["fastest_joint"] = max(extra["fastest_joint"], *(integrity.max_joint_speed(p) for p in pos))
        extra["bone_deviation_cm"] = max(
            extra["bone_deviation_cm"], *(100 * integrity.bone_deviation(p) for p in pos)
        )
        extra["floor_gap_cm"] = max(extra["floor_gap_cm"], *(100 * abs(integrity.floor_gap(p)) for p in pos))
        if name == "readme":
            extra["bows"] += int(gestures.bows(pos[2]))
        if len(pos) > 4:  # a crowd: the share of frames each pair spends overlapping
            d = np.linalg.norm(
                np.stack(pos)[:, None, :, PELVIS, :][..., [0, 2]]
                - np.stack(pos)[None, :, :, PELVIS, :][..., [0, 2]],
                axis=-1,
            )
            share = (d < OVERLAP_M).mean(-1)
            iu = np.triu_indices(len(pos), 1)
            extra["overlapping_pairs"] += int((share[iu] > 0.1).sum())
            continue
        rows = [relations.relation(pos[i], pos[j]) for i in range(len(pos)) for j in range(i + 1, len(pos))]
        first_pairs.append(rows[0])
        all_pairs += rows
        per_seed.append(rows[0])
    pooled = relations.pooled(all_pairs if not scene.partners else first_pairs)
    pooled.update(extra)
    goals = []
    for key, lo, hi in GOALS.get(name, []):
        value = pooled.get(key)
        goals.append({"figure": key, "low": lo, "high": hi, "value": value, "met": bool(lo <= value <= hi)})
    if name == "readme":
        goals.append({"figure": "bows", "low": seeds, "high": seeds, "value": extra["bows"],
                      "met": extra["bows"] == seeds})  # fmt: skip
    for key, high in (
        ("fastest", MAX_PELVIS_SPEED),
        ("fastest_joint", body_check.MAX_JOINT),
        ("bone_deviation_cm", BONE_CM),
        ("floor_gap_cm", body_check.FLOOR_CM),
    ):
        goals.append({"figure": key, "low": 0, "high": high, "value": extra[key], "met": extra[key] <= high})
    return {"pooled": pooled, "seeds": per_seed, "goals": goals, "passed": all(g["met"] for g in goals)}


def report(results: dict, reference: dict | None) -> str:
    lines = ["## Relations of generated pairs beside real pairs", ""]
    rows = {}
    if reference:
        rows["real salsa, test pair"] = reference["test"]
        rows[f"real salsa, all {len(reference['pairs'])} pairs"] = reference["all"]
    for name, r in results.items():
        if "facing_each_other" in r["pooled"]:
            rows[name] = r["pooled"]
    lines += relations.table(rows)
    lines += ["", "| scene | goal | value | met |", "|---|---|---|---|"]
    for name, r in results.items():
        for g in r["goals"]:
            span, met = f"[{g['low']:g}, {g['high']:g}]", "yes" if g["met"] else "no"
            lines.append(f"| {name} | {g['figure']} in {span} | {g['value']:.3g} | {met} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m core.tools.relations", description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", type=Path, default=None)
    ap.add_argument("--cache", type=Path, default=Path("cache/dataset"))
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--steps", type=int, help="steps of the default sampler (default: the product's)")
    ap.add_argument("--quality", action="store_true", help="the paper's sampler (50 DDIM steps)")
    ap.add_argument("--scenes", nargs="*", default=list(SCENES), choices=list(SCENES))
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    gen = Generator(args.checkpoint or default_checkpoint())
    reference = (
        relations.reference(Cache.load(args.cache)) if (args.cache / "manifest.json").exists() else None
    )
    results = {}
    for name in args.scenes:
        base = SamplerSettings.chosen(args.quality, args.steps)
        results[name] = measure_scene(gen, name, SCENES[name], args.seeds, base)
        print(f"{name}: {'pass' if results[name]['passed'] else 'FAIL'}", file=sys.stderr, flush=True)
    print(report(results, reference))
    if args.json:
        args.json.write_text(json.dumps({"results": results, "reference": reference}, indent=1))
    return 0 if all(r["passed"] for r in results.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
