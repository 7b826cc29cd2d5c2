"""``python -m core.tools.sanity``: does a checkpoint do what the prompts say? Measured, not eyeballed.

- "a person walks forward": pelvis ground travel over 4 s (want > 1 m);
- the vocabulary, in words the captions do not use (``core.gestures`` says what counts): a bow
  (head drop >= 12 cm), a kick (an ankle above the other knee), both hands up (both wrists above
  the shoulders in >= 25 % of frames), right / left hand waves (only that wrist up);
- "a person waves with the right hand": share of frames with the right wrist above the right
  shoulder, and the pelvis's largest ground distance from its start (want <= 0.5 m);
- "two people dance salsa together": share of frames within 1.5 m, share interpenetrating, facing
  each other and hands meeting (core.eval.relations), beside the real salsa pairs' when the dataset
  cache is there (``--cache``);
- four people greeting, with and without personal space: share of frames two bodies overlap, and
  the later people's foot skating;
- N = 1, 2, 3, 4 people all generate.
Each check runs over several seeds and reports the share of seeds that pass.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from .. import gestures
from ..data.cache import Cache
from ..eval import metrics, relations
from ..generate import Generator, default_checkpoint
from ..model.precision import PRECISIONS, resolve
from ..scene import PersonSpec, SamplerSettings, SceneRequest
from ..skeleton import JOINT_INDEX

R_WRIST, R_SHOULDER = JOINT_INDEX["right_wrist"], JOINT_INDEX["right_shoulder"]


def one(gen: Generator, settings: SamplerSettings, prompt: str, frames: int = 120) -> np.ndarray:
    (p,) = gen.generate(SceneRequest([PersonSpec(prompt, frames)], "", settings))
    return p.positions


def walk(gen: Generator, settings: SamplerSettings) -> dict:
    travel = gestures.ground_travel(one(gen, settings, "a person walks forward"))
    return {"travel_m": travel, "pass": travel > gestures.WALK_M}


# The vocabulary: paraphrases of the training captions (none is a caption itself), 4 s each.
def bow(gen: Generator, settings: SamplerSettings) -> dict:
    p = one(gen, settings, "someone takes a deep bow")
    return {"head_drop_m": gestures.head_drop(p), "pass": gestures.bows(p)}


def kick(gen: Generator, settings: SamplerSettings) -> dict:
    p = one(gen, settings, "a fighter throws a kick")
    return {"ankle_over_knee_m": gestures.kick_height(p), "pass": gestures.kicks(p)}


def hands_up(gen: Generator, settings: SamplerSettings) -> dict:
    p = one(gen, settings, "somebody lifts both hands up high")
    return {"both_wrists_up": gestures.both_up_share(p), "pass": gestures.raises_both_hands(p)}


def wave_right(gen: Generator, settings: SamplerSettings) -> dict:
    p = one(gen, settings, "someone waves their right hand")
    return {"right_up": gestures.wrist_up_share(p, "right"), "left_up": gestures.wrist_up_share(p, "left"),
            "pass": gestures.waves(p, "right")}  # fmt: skip


def wave_left(gen: Generator, settings: SamplerSettings) -> dict:
    p = one(gen, settings, "the person waves their left hand")
    return {"left_up": gestures.wrist_up_share(p, "left"), "right_up": gestures.wrist_up_share(p, "right"),
            "pass": gestures.waves(p, "left")}  # fmt: skip


def wave(gen: Generator, settings: SamplerSettings) -> dict:
    request = SceneRequest([PersonSpec("a person waves with the right hand", 120)], "", settings)
    (p,) = gen.generate(request)
    raised = float((p.positions[:, R_WRIST, 1] > p.positions[:, R_SHOULDER, 1]).mean())
    drift = float(np.linalg.norm(p.positions[:, 0, [0, 2]] - p.positions[0, 0, [0, 2]], axis=-1).max())
    return {"wrist_above_shoulder": raised, "pelvis_drift_m": drift, "pass": raised > 0.2 and drift <= 0.5}


def salsa(gen: Generator, settings: SamplerSettings) -> dict:
    people = [
        PersonSpec("a person dances salsa", 150),
        PersonSpec("a person dances salsa with their partner", 150),
    ]
    a, b = gen.generate(SceneRequest(people, "two people dance salsa together", settings))
    dist = np.linalg.norm(a.positions[:, 0, [0, 2]] - b.positions[:, 0, [0, 2]], axis=-1)
    close = float((dist < 1.5).mean())
    pen = float(metrics.interpenetration_ratio(a.positions, b.positions, tolerance=0.02))
    rel = relations.relation(a.positions, b.positions)
    return {"within_1_5m": close, "interpenetrating": pen, "mean_distance_m": float(dist.mean()),
            "facing_each_other": rel["facing_each_other"], "hand_contact": rel["hand_contact"],
            "facing_dot": rel["facing_dot"], "pass": close > 0.5 and pen < 0.5}  # fmt: skip


def crowd(gen: Generator, settings: SamplerSettings) -> dict:
    out = {}
    for n in (1, 2, 3, 4):
        people = [
            PersonSpec(t, 60)
            for t in ("a person waves", "a person walks", "a person bows", "a person claps")[:n]
        ]
        start = time.perf_counter()
        result = gen.generate(SceneRequest(people, "people meet", settings))
        ok = len(result) == n and all(np.isfinite(p.positions).all() for p in result)
        out[f"n{n}"] = {"ok": ok, "seconds": round(time.perf_counter() - start, 2)}
    out["pass"] = all(v["ok"] for v in out.values() if isinstance(v, dict))
    return out


def spacing(gen: Generator, settings: SamplerSettings) -> dict:
    """Four people greeting, with the default personal space and without: how often two bodies
    overlap, and what keeping them apart costs the later people's feet."""
    texts = (
        "a person waves with the right hand",
        "a person walks up to them",
        "a person bows",
        "a person claps",
    )
    out = {}
    for label, s in (("kept", settings), ("free", replace(settings, min_distance=0.0))):
        result = gen.generate(SceneRequest([PersonSpec(t, 120) for t in texts], "people greet each other", s))
        pairs = [(a, b) for a in range(len(result)) for b in range(a + 1, len(result))]
        pen = [
            metrics.interpenetration_ratio(result[a].positions, result[b].positions, tolerance=0.02)
            for a, b in pairs
        ]
        out[f"interpenetrating_{label}"] = float(np.mean(pen))
        out[f"later_skating_{label}"] = float(
            np.mean([metrics.foot_skating_ratio(p.positions) for p in result[1:]])
        )
    out["pass"] = out["interpenetrating_kept"] <= out["interpenetrating_free"]
    return out


VOCABULARY = {
    "walk": walk,
    "bow": bow,
    "kick": kick,
    "hands_up": hands_up,
    "wave_right": wave_right,
    "wave_left": wave_left,
}
CHECKS = {**VOCABULARY, "wave": wave, "salsa": salsa, "spacing": spacing, "crowd": crowd}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m core.tools.sanity", description=__doc__)
    p.add_argument("--checkpoint", default=str(default_checkpoint()))
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--steps", type=int, help="steps of the default sampler (default: the product's)")
    p.add_argument("--quality", action="store_true", help="the paper's sampler (50 DDIM steps)")
    p.add_argument("--precision", choices=PRECISIONS, default="auto", help="the denoiser's float type")
    p.add_argument("--json", help="also write the results here")
    p.add_argument("--cache", type=Path, default=Path("cache/dataset"), help="real pairs to compare with")
    p.add_argument("--only", nargs="+", choices=sorted(CHECKS), help="run just these checks")
    p.add_argument(
        "--no-mirror", action="store_true", help="sample left-handed prompts as they are (no mirror rule)"
    )
    args = p.parse_args(argv)
    gen = Generator(args.checkpoint)
    base = SamplerSettings.chosen(
        args.quality, args.steps, precision=args.precision, mirror_left_prompts=not args.no_mirror
    )
    print(f"precision {args.precision}: {resolve(args.precision)}", flush=True)
    report = {}
    for name, check in CHECKS.items():
        if args.only and name not in args.only:
            continue
        runs = [check(gen, replace(base, seed=seed)) for seed in range(args.seeds if name != "crowd" else 1)]
        keys = [k for k in runs[0] if k != "pass" and not isinstance(runs[0][k], dict)]
        summary = {k: round(float(np.mean([r[k] for r in runs])), 3) for k in keys}
        summary["passed_seeds"] = f"{sum(r['pass'] for r in runs)}/{len(runs)}"
        if name == "crowd":
            summary.update({k: v for k, v in runs[0].items() if isinstance(v, dict)})
        report[name] = summary
        print(f"{name:<6} {json.dumps(summary)}", flush=True)
        if name == "salsa" and (args.cache / "manifest.json").exists():
            real = relations.reference(Cache.load(args.cache))["all"]
            keys = ("facing_each_other", "hand_contact", "facing_dot", "distance_mean_m", "inside_each_other")
            report["salsa_real_pairs"] = {k: round(real[k], 3) for k in keys}
            print(f"{'':<6} real pairs {json.dumps(report['salsa_real_pairs'])}", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            meta = {"checkpoint": args.checkpoint, "steps": args.steps, "precision": args.precision,
                    "mirror_left_prompts": not args.no_mirror}  # fmt: skip
            json.dump({**meta, "results": report}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
