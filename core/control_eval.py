"""``python -m core.control_eval``: how closely generated people follow a pelvis path, and what it costs.

Held-out test clips give the targets: each single-person test clip (cropped to at most 10 s, in the
crop's canonical frame) is generated from its first caption with its OWN real pelvis ground path
(x, z) as the control, once on every frame ("path") and once on 5 evenly spaced way-points
("waypoints"). Settings: no control, explicit guidance only, implicit guidance only (the trained
control branch; only where the checkpoint has one) and both. Every setting of one clip and seed
starts from the same noise, so differences against "no control" are paired.

Per setting: the pelvis ground error on the controlled frames (core.metrics.pelvis_path_error:
mean in cm, share of controlled frames beyond 20 / 50 cm, share of sequences with any frame beyond
them), foot skating (core.metrics.foot_skating_ratio) and its paired change against no control,
and realism through the single-person evaluator (core.evaluator): FID against the real test clips,
R-precision top-3 of the clip captions, the embedding distance to the real clip and the embedding
shift against the uncontrolled generation. Values are means over ``--seeds`` generation seeds with
95 % intervals (1.96·std/√n) over them; the clip set is the same for every seed.

Two people: the salsa test pair (or a synthetic test pair when the split has no real one) in the
lead's canonical frame; person 1 follows its real path, person 2 its own while conditioned on
person 1 (FreeMotion's recursion). For every controlled setting the scene is generated again with
person 2 uncontrolled, and person 1 must come out bit-identical.

Writes ``--out`` (docs/CONTROL.md) and ``--json`` (docs/control.json).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import integrity, layout, metrics, motion
from .evaluate import aggregate, cell, features_of, retrieval_metrics, select, sha256, shown, start_run

REPO = Path(__file__).resolve().parents[1]
MIN_GEN_FRAMES, MAX_CLIP_FRAMES = 30, layout.MAX_FRAMES - 1  # what generate() accepts; 10 s crops
WAYPOINTS = 5
GOAL_CM = 3.0  # mean pelvis error with both guidances
GOAL_SKATING = 0.02  # largest allowed rise of the foot-skating ratio against no control
THRESHOLDS = metrics.CONTROL_THRESHOLDS  # 0.2 m, 0.5 m

# setting -> (explicit, implicit)
SETTINGS = {
    "none": (False, False),
    "explicit": (True, False),
    "implicit": (False, True),
    "both": (True, True),
}
VARIANTS = {"path": "every frame", "waypoints": f"{WAYPOINTS} way-points"}
REAL = "real clips"


# --- targets ---------------------------------------------------------------------------------------


@dataclass
class Clip:
    """One test person: features [T, 262] in the crop's canonical frame, its first caption, and the
    real pelvis ground path [T, 2] (x, z) that becomes the control target."""

    key: str
    text: str
    features: np.ndarray
    path: np.ndarray

    @property
    def frames(self) -> int:
        return len(self.features)


@dataclass
class Pair:
    """Two people in person 1's canonical frame, with their captions and real pelvis paths."""

    key: str
    texts: tuple[str, str]
    interaction: str
    features: tuple[np.ndarray, np.ndarray]
    paths: tuple[np.ndarray, np.ndarray]
    real: bool

    @property
    def frames(self) -> int:
        return len(self.features[0])


def pelvis_path(features: np.ndarray) -> np.ndarray:
    """The pelvis ground path [T, 2] (x, z) of features [T, 262]."""
    return motion.positions_from_features(features)[:, 0][:, [0, 2]].astype(np.float64)


def waypoint_mask(frames: int, count: int = WAYPOINTS) -> np.ndarray:
    """[frames] bool: ``count`` evenly spaced controlled frames, first and last included."""
    mask = np.zeros(frames, bool)
    mask[np.unique(np.round(np.linspace(0, frames - 1, min(count, frames))).astype(int))] = True
    return mask


def masked_path(path: np.ndarray, mask: np.ndarray) -> np.ndarray | None:
    """The PersonSpec.path of a control: targets on ``mask``, NaN elsewhere; None when nothing is
    controlled (so an empty mask is the same request as no control at all)."""
    mask = np.asarray(mask, bool)
    if not mask.any():
        return None
    return np.where(mask[:, None], np.asarray(path, np.float64), np.nan)


def _crop(rng: np.random.Generator, frames: int, length: int) -> slice:
    if frames <= length:
        return slice(0, frames)
    s = int(rng.integers(0, frames - length + 1))
    return slice(s, s + length)


def test_clips(
    cache, split: str, limit: int | None, seed: int, max_frames: int = MAX_CLIP_FRAMES
) -> tuple[list[Clip], int]:
    """(clips, number skipped as shorter than generate() accepts): single-person clips of ``split``
    (no pair members), a seeded choice of ``limit`` of them, each a seeded crop of at most
    ``max_frames`` frames re-expressed in its own canonical frame."""
    from .data.dataset import recanonicalize

    entries = [c for c in cache.clips(split) if "partner_start" not in c and c.get("texts")]
    usable = [c for c in entries if c["frames"] >= MIN_GEN_FRAMES]
    rng = np.random.default_rng(seed)
    clips = []
    for i in select(len(usable), limit, seed):
        c = usable[i]
        (feats,) = recanonicalize(cache.clip(c)[_crop(rng, c["frames"], max_frames)])
        clips.append(Clip(c["id"], c["texts"][0], feats, pelvis_path(feats)))
    return clips, len(entries) - len(usable)


def test_pair(cache, split: str, seed: int, max_frames: int = MAX_CLIP_FRAMES) -> Pair | None:
    """The split's first real pair (the salsa test pair), else its first synthetic pair, in person
    1's canonical frame; None when the split has neither."""
    from .data.dataset import recanonicalize, rigid
    from .rotations import y_rotation

    rng = np.random.default_rng(seed)
    real = [c for c in cache.clips(split) if "partner_start" in c and c["frames"] >= MIN_GEN_FRAMES]
    if real:
        c = real[0]
        w = _crop(rng, c["frames"], max_frames)
        a, b = recanonicalize(cache.clip(c, "start")[w], cache.clip(c, "partner_start")[w])
        inter = (c.get("interaction_texts") or [""])[0]
        texts = (c["texts"][0], c["partner_texts"][0])
        return Pair(c["id"], texts, inter, (a, b), (pelvis_path(a), pelvis_path(b)), True)
    by_id = {c["id"]: c for c in cache.manifest["clips"]}
    for p in cache.manifest.get("synthetic_pairs", []):
        if p["split"] != split:
            continue
        ca, cb = by_id[p["a"]], by_id[p["b"]]
        n = min(ca["frames"], cb["frames"], max_frames)
        if n < MIN_GEN_FRAMES:
            continue
        (a,) = recanonicalize(cache.clip(ca)[_crop(rng, ca["frames"], n)])
        (b,) = recanonicalize(cache.clip(cb)[_crop(rng, cb["frames"], n)])
        b = rigid(b, y_rotation(p["heading"]), np.array([p["offset"][0], 0.0, p["offset"][1]]))
        a, b = recanonicalize(a, b)
        inter = (p.get("interaction_texts") or [""])[0]
        texts = (ca["texts"][0], cb["texts"][0])
        return Pair(f"{p['a']}+{p['b']}", texts, inter, (a, b), (pelvis_path(a), pelvis_path(b)), False)
    return None


# --- metrics of one set: pure functions on joints and embeddings -----------------------------------------


def control_metrics(
    positions: list[np.ndarray], paths: list[np.ndarray], masks: list[np.ndarray]
) -> dict[str, float]:
    """Pelvis ground error of generated joints [F, 22, 3] against paths [F, 2] on the controlled
    frames of masks [F], one sequence at a time (lengths differ), averaged over sequences:
    ``pelvis_cm`` the mean error, ``max_cm`` the largest, ``frame_fail@th`` the share of controlled
    frames beyond th metres, ``sequence_fail@th`` the share of sequences with any such frame."""
    per = [
        metrics.pelvis_path_error(p[None], t[None], m[None], THRESHOLDS)
        for p, t, m in zip(positions, paths, masks, strict=True)
    ]
    out = {
        "pelvis_cm": 100.0 * float(np.mean([e.mean_error for e in per])),
        "max_cm": 100.0 * float(np.max([e.max_error for e in per])),
    }
    for k, th in enumerate(THRESHOLDS):
        out[f"frame_fail@{th:g}"] = float(np.mean([e.frame_fail[k] for e in per]))
        out[f"sequence_fail@{th:g}"] = float(np.mean([e.sequence_fail[k] for e in per]))
    return out


def skating(positions: list[np.ndarray]) -> np.ndarray:
    """Foot-skating ratio per sequence."""
    return np.array([metrics.foot_skating_ratio(p) for p in positions], dtype=np.float64)


def realism_metrics(
    texts_emb: np.ndarray,
    gen_emb: np.ndarray,
    real_emb: np.ndarray,
    reference_emb: np.ndarray,
    batch_size: int,
    rng: np.random.Generator,
    none_emb: np.ndarray | None = None,
) -> dict[str, float]:
    """Realism of one generated set through the evaluator (embeddings [N, D], row i = clip i):
    ``fid`` against the real reference set (6x embeddings, as the protocol), ``top1..3`` R-precision
    at ``batch_size`` (absent when the set holds fewer clips or the batch is below 4),
    ``emb_to_real`` the mean distance to the real clip's embedding and ``emb_shift`` to the
    uncontrolled generation's (when ``none_emb`` is given)."""
    s = metrics.EMB_SCALE
    out = {}
    if len(gen_emb) >= 2:  # a covariance needs two samples
        out["fid"] = metrics.fid(s * np.asarray(reference_emb), s * np.asarray(gen_emb))
    if batch_size >= 4:
        r = retrieval_metrics(texts_emb, gen_emb, [batch_size], rng)
        out.update({f"top{k}": r[f"top{k}@{batch_size}"] for k in (1, 2, 3) if f"top{k}@{batch_size}" in r})
    out["emb_to_real"] = float(np.linalg.norm(gen_emb - real_emb, axis=1).mean())
    if none_emb is not None:
        out["emb_shift"] = float(np.linalg.norm(gen_emb - none_emb, axis=1).mean())
    return out


def goal(rows: dict[str, dict], setting: str) -> dict:
    """The goal on one variant's aggregated rows: ``setting``'s mean pelvis error at most GOAL_CM and
    its mean foot-skating change against no control at most GOAL_SKATING."""
    stats = rows.get(setting)
    if stats is None:
        return {"setting": setting, "met": False, "why": "not evaluated"}
    err = stats["pelvis_cm"]["mean"]
    delta = stats["skating_delta"]["mean"]
    out = {
        "setting": setting,
        "pelvis_cm": err,
        "pelvis_cm_ci": stats["pelvis_cm"]["ci"],
        "pelvis_ok": bool(err <= GOAL_CM),
        "skating_delta": delta,
        "skating_delta_ci": stats["skating_delta"]["ci"],
        "skating_ok": bool(delta <= GOAL_SKATING),
    }
    out["met"] = out["pelvis_ok"] and out["skating_ok"]
    return out


# --- generation ------------------------------------------------------------------------------------------


@dataclass
class Runner:
    """Generation through the product API (core.generate.Generator), timed per setting."""

    generator: object
    steps: int
    guidance: float
    strength: float = 1.0
    timers: dict = field(default_factory=dict)

    def settings(self, setting: str, seed: int):
        from .scene import SamplerSettings

        explicit, implicit = SETTINGS[setting]
        return SamplerSettings(
            steps=self.steps,
            guidance_scale=self.guidance,
            seed=seed,
            explicit_control=explicit,
            implicit_control=implicit,
            control_strength=self.strength,
        )

    def scene(
        self,
        texts: list[str],
        frames: int,
        paths: list[np.ndarray | None],
        seeds: list[int],
        setting: str,
        interaction: str = "",
    ) -> list[np.ndarray]:
        """Joints [frames, 22, 3] per person; ``paths`` as PersonSpec.path (None: free); under
        "none" every path is dropped."""
        from .scene import PersonSpec, SceneRequest

        if setting == "none":
            paths = [None] * len(texts)
        people = [PersonSpec(t, frames, path=p, seed=s) for t, p, s in zip(texts, paths, seeds, strict=True)]
        t0 = time.perf_counter()
        out = self.generator.generate(SceneRequest(people, interaction, self.settings(setting, seeds[0])))
        timer = self.timers.setdefault(setting, [0.0, 0])
        timer[0] += time.perf_counter() - t0
        timer[1] += len(people)
        return [p.positions for p in out]

    def person(self, text: str, frames: int, path: np.ndarray | None, seed: int, setting: str) -> np.ndarray:
        return self.scene([text], frames, [path], [seed], setting)[0]


def replication_seed(seed: int, rep: int) -> int:
    return seed + 1_000_003 * rep


def single_replication(
    rep_seed: int,
    clips: list[Clip],
    runner: Runner,
    settings: list[str],
    evaluator=None,
    reference_emb: np.ndarray | None = None,
    batch_size: int = 16,
    progress=None,
) -> dict:
    """One seed over every clip: {"rows": {variant: {setting: metrics}}, "per_clip": [...]}."""
    controlled = [s for s in settings if s != "none"]
    masks = {
        "path": [np.ones(c.frames, bool) for c in clips],
        "waypoints": [waypoint_mask(c.frames) for c in clips],
    }
    joints = {"none": []}
    joints.update({(v, s): [] for v in VARIANTS for s in controlled})
    for i, c in enumerate(clips):
        if progress is not None:
            progress(i, len(clips), c.key)
        seed = rep_seed + 17 * i
        joints["none"].append(runner.person(c.text, c.frames, None, seed, "none"))
        for v in VARIANTS:
            target = masked_path(c.path, masks[v][i])
            for s in controlled:
                joints[(v, s)].append(runner.person(c.text, c.frames, target, seed, s))

    paths = [c.path for c in clips]
    skate_none = skating(joints["none"])
    emb = {}
    if evaluator is not None:
        texts_emb = evaluator.embed_texts([c.text for c in clips])
        real_emb = evaluator.embed_motions([c.features[:, None] for c in clips])
        for key, js in joints.items():
            emb[key] = evaluator.embed_motions([features_of([j]) for j in js])
        bs = min(batch_size, len(clips))

    def rng():  # the same batch shuffle for every row of this seed
        return np.random.default_rng(rep_seed + 5)

    rows: dict[str, dict[str, dict]] = {v: {} for v in VARIANTS}
    per_clip = []
    for v in VARIANTS:
        for s in settings:
            js = joints["none"] if s == "none" else joints[(v, s)]
            row = control_metrics(js, paths, masks[v])
            sk = skating(js)
            row["foot_skating"] = float(sk.mean())
            row["skating_delta"] = float((sk - skate_none).mean())
            row.update(integrity.body_means(js))
            if evaluator is not None:
                e = emb["none"] if s == "none" else emb[(v, s)]
                none_emb = None if s == "none" else emb["none"]
                row.update(realism_metrics(texts_emb, e, real_emb, reference_emb, bs, rng(), none_emb))
            rows[v][s] = row
            for i, c in enumerate(clips):
                err = metrics.pelvis_path_error(js[i][None], paths[i][None], masks[v][i][None])
                per_clip.append(
                    {
                        "variant": v,
                        "setting": s,
                        "clip": c.key,
                        "frames": c.frames,
                        "pelvis_cm": 100.0 * err.mean_error,
                        "max_cm": 100.0 * err.max_error,
                        "foot_skating": float(sk[i]),
                    }
                )
    return {"rows": rows, "per_clip": per_clip}


def real_row(clips: list[Clip], evaluator, reference_emb, batch_size: int, rng) -> dict[str, float]:
    """The real clips themselves: their foot skating and realism (the floor of the realism columns)."""
    joints = [motion.positions_from_features(c.features) for c in clips]
    row = {"foot_skating": float(skating(joints).mean()), **integrity.body_means(joints)}
    if evaluator is not None:
        texts_emb = evaluator.embed_texts([c.text for c in clips])
        real_emb = evaluator.embed_motions([c.features[:, None] for c in clips])
        row.update(
            realism_metrics(texts_emb, real_emb, real_emb, reference_emb, min(batch_size, len(clips)), rng)
        )
    return row


def pair_replication(rep_seed: int, pair: Pair, runner: Runner, settings: list[str]) -> dict:
    """One seed of the two-person recursion: per setting the errors and skating of both people, and,
    for controlled settings, whether person 1 is bit-identical when person 2's path is dropped."""
    seeds = [rep_seed + 101, rep_seed + 102]
    texts, T = list(pair.texts), pair.frames
    full = [np.ones(T, bool)] * 2
    joints = {}
    out: dict[str, dict] = {}
    for s in settings:
        joints[s] = runner.scene(texts, T, list(pair.paths), seeds, s, pair.interaction)
    sk_none = skating(joints["none"])
    for s in settings:
        js = joints[s]
        sk = skating(js)
        row = {}
        for k in range(2):
            m = control_metrics([js[k]], [pair.paths[k]], [full[k]])
            row.update({f"p{k + 1}_{name}": value for name, value in m.items()})
            row[f"p{k + 1}_foot_skating"] = float(sk[k])
            row[f"p{k + 1}_skating_delta"] = float(sk[k] - sk_none[k])
            row.update({f"p{k + 1}_{name}": v for name, v in integrity.body_means([js[k]]).items()})
        if s != "none":
            free2 = runner.scene(texts, T, [pair.paths[0], None], seeds, s, pair.interaction)
            row["p1_identical"] = float(np.array_equal(free2[0], js[0]))
            row["p2_moved_by_control"] = float(not np.array_equal(free2[1], js[1]))
        out[s] = row
    return out


# --- the report ------------------------------------------------------------------------------------------


def table(rows: dict[str, dict[str, dict]], columns: list[tuple[str, str, int]]) -> str:
    """Markdown: one line per row name, ``columns`` as (metric key, header, digits); '–' if absent."""
    lines = ["| Setting | " + " | ".join(h for _, h, _ in columns) + " |", "|---|" + "---|" * len(columns)]
    for name, stats in rows.items():
        lines.append(f"| {name} | " + " | ".join(cell(stats.get(k), d) for k, _, d in columns) + " |")
    return "\n".join(lines)


def single_columns(bs: int) -> list[tuple[str, str, int]]:
    cols = [("pelvis_cm", "Pelvis err (cm) ↓", 2), ("max_cm", "Max (cm)", 1)]
    for th in THRESHOLDS:
        cols.append((f"frame_fail@{th:g}", f"Frames > {100 * th:.0f} cm", 3))
    for th in THRESHOLDS:
        cols.append((f"sequence_fail@{th:g}", f"Seqs > {100 * th:.0f} cm", 3))
    cols += [
        ("foot_skating", "Foot skating ↓", 3),
        ("skating_delta", "Δ skating vs none", 3),
        ("fid", "FID ↓", 2),
        ("top3", f"R-prec top3 @{bs} ↑", 3),
        ("emb_to_real", "Emb. dist to real ↓", 3),
        ("emb_shift", "Emb. shift vs none", 3),
    ]
    return cols + [(key, header, 1) for key, header in integrity.BODY_COLUMNS]


PAIR_COLUMNS = [
    ("p1_pelvis_cm", "P1 pelvis err (cm)", 2),
    ("p1_frame_fail@0.2", "P1 frames > 20 cm", 3),
    ("p2_pelvis_cm", "P2 pelvis err (cm)", 2),
    ("p2_frame_fail@0.2", "P2 frames > 20 cm", 3),
    ("p2_frame_fail@0.5", "P2 frames > 50 cm", 3),
    ("p1_foot_skating", "P1 skating", 3),
    ("p2_foot_skating", "P2 skating", 3),
    ("p2_skating_delta", "P2 Δ skating", 3),
    ("p1_identical", "P1 bit-identical without P2's path", 2),
    ("p2_pelvis_speed", "P2 max pelvis (m/s)", 1),
    ("p2_facing_deg", "P2 facing vs travel (°)", 1),
]


def _goal_line(g: dict, label: str) -> str:
    if "pelvis_cm" not in g:
        return f"- {label}: {g['setting']} not evaluated."
    verdict = "**met**" if g["met"] else "**not met**"
    return (
        f"- {label} ({g['setting']}): mean pelvis error {g['pelvis_cm']:.2f} ± {g['pelvis_cm_ci']:.2f} cm "
        f"({'≤' if g['pelvis_ok'] else '>'} {GOAL_CM:g} cm), foot-skating change "
        f"{g['skating_delta']:+.3f} ± {g['skating_delta_ci']:.3f} "
        f"({'≤' if g['skating_ok'] else '>'} {GOAL_SKATING:g}): {verdict}."
    )


def build_report(result: dict) -> str:
    r = result
    st = r["settings"]
    bs = st["batch_size_used"]
    cache = r.get("data", {}).get("cache", "a cache in memory")
    lines = [
        "# Spatial control: following a pelvis path",
        "",
        f"Generated by `core/control_eval.py` on {r['date']} in {r['wall_seconds'] / 60:.1f} min of wall "
        "time.",
        "",
        "```",
        r["command"],
        "```",
        "",
        "## Setup",
        "",
        f"- Checkpoint: `{r['checkpoint']['path']}`, sha256 `{r['checkpoint']['sha256']}` (stage "
        f"{r['checkpoint']['stage']}, {r['checkpoint']['steps']} training steps, control branch: "
        f"{'yes' if r['checkpoint']['control_branch'] else 'no'}).",
        f"- Evaluator: {r['evaluator']['text']}.",
        f"- Data: `{cache}` (git commit {r.get('git_commit', '?')}), split `{st['split']}`: "
        f"{st['clips']} single-person clips "
        f"(seeded choice, seed {st['seed']}, of {st['available']} usable; {st['skipped_short']} shorter than "
        f"{MIN_GEN_FRAMES} frames left out), each cropped to at most {MAX_CLIP_FRAMES} frames "
        f"({st['mean_frames']:.0f} on average) in the crop's canonical frame; prompt = the clip's first "
        "caption; target = the clip's own real pelvis ground path (x, z).",
        f"- Variants: `path` controls every frame; `waypoints` controls {WAYPOINTS} evenly spaced frames "
        "(first and last included); errors are measured on the controlled frames only.",
        f"- Sampling: DDIM {st['steps']} steps, guidance {st['guidance']}, control strength "
        f"{st['strength']}; "
        f"{st['seeds']} generation seeds {st['seed_list']} (clip i of a seed uses seed + 17·i; every setting "
        "of a clip starts from the same noise). Values are mean ± 1.96·std/√n over the seeds "
        "(generation randomness only: the clip set is fixed).",
        f"- Generation time: {r['timing_text']}.",
        "",
        r["branch_note"],
        "",
        "## Goal",
        "",
        f"Mean pelvis error ≤ {GOAL_CM:g} cm with both guidances, and the foot-skating ratio raised by at "
        f"most {GOAL_SKATING:g} against no control.",
        "",
        _goal_line(r["goal"]["path"], "Every frame"),
        _goal_line(r["goal"]["waypoints"], f"{WAYPOINTS} way-points"),
        "",
        "## One person",
        "",
        "Foot skating: share of frame transitions in which a grounded toe slides (GMD/OmniControl "
        "definition, core.metrics). Δ skating is paired per clip and seed against no control. The last "
        "five columns judge the whole body (core.integrity): mean |bone length − skeleton|, the lowest "
        "joint's height on the median frame, the fastest pelvis and joint over 0.1 s, and the hips' "
        "facing against the direction of travel where the person moves. Explicit guidance ends with "
        "the pelvis on the path by construction (its last iterations translate the body onto it), so a "
        "0.00 cm error says nothing about the body: these columns and Δ skating do. Realism "
        f"through the single-person evaluator: FID against all {r['evaluator'].get('reference')} real "
        f"test people (6× embeddings; few samples, so biased upwards: compare rows), R-precision top-3 "
        f"in batches of {bs} (chance {min(3, bs) / max(bs, 1):.3f}), embedding distance to the real "
        "clip, and embedding shift against the uncontrolled generation of the same clip and seed.",
        "",
    ]
    for v, label in VARIANTS.items():
        lines += [f"### Control on {label} (`{v}`)", ""]
        rows = dict(r["aggregate"][v])
        if v == "path" and REAL in r["aggregate"]:
            rows[REAL] = r["aggregate"][REAL]
        lines += [table(rows, single_columns(bs)), ""]
    lines += ["## Two people", ""]
    if r.get("pair") is None:
        lines += ["The split holds no pair; not evaluated.", ""]
    else:
        p = r["pair"]
        lines += [
            f"{'Real' if p['real'] else 'Synthetic'} test pair `{p['key']}` ({p['frames']} frames), texts "
            f"{p['texts'][0]!r} / {p['texts'][1]!r}, interaction {p['interaction']!r}. Person 1 follows its "
            "real pelvis path, person 2 its own while conditioned on person 1 (both on every frame). The "
            "last column regenerates each controlled scene with person 2 uncontrolled: 1.00 means "
            "person 1 came out bit-identical in every seed.",
            "",
            table(p["aggregate"], PAIR_COLUMNS),
            "",
            p["identity_text"],
            "",
        ]
    return "\n".join(lines)


# --- the run ---------------------------------------------------------------------------------------------


def evaluate_control(
    generator, cache, evaluators=None, *, split="test", max_clips=16, steps=20, seeds=2, seed=0,
    guidance=None, strength=1.0, batch_size=16, pairs=True, log=None,
) -> dict:  # fmt: skip
    """Everything but the files: the result dictionary that docs/control.json holds."""
    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    start = time.time()
    has_branch = bool(generator.model.has_control_branch)
    settings = list(SETTINGS) if has_branch else ["none", "explicit"]
    guidance = guidance if guidance is not None else generator.checkpoint.config.cfg_scale
    runner = Runner(generator, steps, guidance, strength)
    clips, skipped = test_clips(cache, split, max_clips, seed)
    if not clips:
        raise ValueError(f"no usable single-person clips in split {split!r}")
    available = sum(
        1
        for c in cache.clips(split)
        if "partner_start" not in c and c.get("texts") and c["frames"] >= MIN_GEN_FRAMES
    )
    evaluator = reference_emb = None
    if evaluators is not None:
        from .evaluator import SampleSource

        evaluator = evaluators.single
        reference = SampleSource(cache, split, 1, seed=seed).all_items()
        reference_emb = evaluator.embed_motions([s.motion for s in reference])
    meta = generator.checkpoint.metadata
    rep_seeds = [replication_seed(seed, r) for r in range(seeds)]
    reps = []
    for r, rs in enumerate(rep_seeds):

        def progress(i, n, key, r=r):
            log(f"seed {r + 1}/{seeds} clip {i + 1}/{n} {key} | {(time.time() - start) / 60:.1f} min")

        reps.append(
            single_replication(rs, clips, runner, settings, evaluator, reference_emb, batch_size, progress)
        )
    agg = {v: {s: aggregate([rep["rows"][v][s] for rep in reps]) for s in settings} for v in VARIANTS}
    bs = min(batch_size, len(clips))
    real = real_row(clips, evaluator, reference_emb, batch_size, np.random.default_rng(rep_seeds[0] + 5))
    agg[REAL] = aggregate([real])
    target = "both" if has_branch else "explicit"
    result = {
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "command": "core.control_eval.evaluate_control(...)",
        "checkpoint": {
            "path": shown(generator.path),
            "sha256": sha256(generator.path, 64),
            "stage": meta.get("stage"),
            "steps": meta.get("steps"),
            "control_branch": has_branch,
        },
        "evaluator": {
            "text": "given by the caller" if evaluator is not None else "not used; realism columns left out",
            "reference": None if reference_emb is None else len(reference_emb),
        },
        "settings": {
            "split": split,
            "clips": len(clips),
            "available": available,
            "skipped_short": skipped,
            "mean_frames": float(np.mean([c.frames for c in clips])),
            "steps": steps,
            "guidance": guidance,
            "strength": strength,
            "seeds": seeds,
            "seed": seed,
            "seed_list": rep_seeds,
            "batch_size": batch_size,
            "batch_size_used": bs,
            "settings": settings,
            "waypoints": WAYPOINTS,
            "thresholds_m": list(THRESHOLDS),
        },
        "clips": [{"key": c.key, "frames": c.frames, "text": c.text} for c in clips],
        "aggregate": agg,
        "replications": [rep["rows"] for rep in reps],
        "per_clip": [dict(row, seed=rs) for rep, rs in zip(reps, rep_seeds) for row in rep["per_clip"]],
        "goal": {v: goal(agg[v], target) for v in VARIANTS},
        "goal_setting": target,
        "branch_note": (
            "The checkpoint has a control branch: all four settings are evaluated."
            if has_branch
            else "**This checkpoint has no control branch: implicit guidance cannot be evaluated, so the "
            "`implicit` and `both` rows are absent; with this checkpoint `both` is exactly `explicit` "
            "(generate() ignores implicit control without a branch), so the goal is checked on `explicit`.**"
        ),
    }
    pair = test_pair(cache, split, seed) if pairs else None
    if pair is not None:
        prs = []
        for r, rs in enumerate(rep_seeds):
            log(f"seed {r + 1}/{seeds} two people {pair.key} | {(time.time() - start) / 60:.1f} min")
            prs.append(pair_replication(rs, pair, runner, settings))
        pagg = {s: aggregate([p[s] for p in prs]) for s in settings}
        identical = all(p[s]["p1_identical"] == 1.0 for p in prs for s in settings if s != "none")
        moved = all(p[s]["p2_moved_by_control"] == 1.0 for p in prs for s in settings if s != "none")
        result["pair"] = {
            "key": pair.key,
            "real": pair.real,
            "frames": pair.frames,
            "texts": list(pair.texts),
            "interaction": pair.interaction,
            "aggregate": pagg,
            "replications": prs,
            "person1_identical": identical,
            "person2_changed": moved,
            "identity_text": (
                f"Person 1 bit-identical with and without person 2's path in every controlled setting "
                f"and seed: **{'yes' if identical else 'NO'}**; person 2's control changed person 2 in "
                f"every one: {'yes' if moved else 'no'}."
            ),
        }
    else:
        result["pair"] = None
    result["timing"] = {s: {"seconds": t[0], "person_clips": t[1]} for s, t in runner.timers.items()}
    result["timing_text"] = ", ".join(
        f"{s} {t[0] / max(t[1], 1):.2f} s per person-clip ({t[1]})" for s, t in runner.timers.items()
    )
    result["wall_seconds"] = time.time() - start
    return result


def run(args, log=None) -> dict:
    from .evaluator import load_evaluators, weight_paths
    from .provenance import git_commit

    log, start, cache, generator = start_run(args, log)
    evaluators, ev_text, ev_info = None, "not used (--no-realism)", {}
    if not args.no_realism:
        try:
            evaluators = load_evaluators(args.evaluator)
            w, _ = weight_paths(args.evaluator)
            ev_info = {"path": shown(w), "sha256": sha256(w, 64), "steps": evaluators.metadata.get("steps")}
            ev_text = f"`{ev_info['path']}` (sha256 `{ev_info['sha256'][:12]}`, single-person variant)"
        except (FileNotFoundError, ValueError) as exc:
            ev_text = f"not available ({exc}); realism columns left out"
            log(ev_text)
    result = evaluate_control(
        generator,
        cache,
        evaluators,
        split=args.split,
        max_clips=args.max_clips,
        steps=args.steps,
        seeds=args.seeds,
        seed=args.seed,
        guidance=args.guidance,
        strength=args.strength,
        batch_size=args.batch_size,
        pairs=not args.no_pairs,
        log=log,
    )
    result["evaluator"].update(ev_info, text=ev_text)
    result.update(
        {
            "command": "python -m core.control_eval " + " ".join(args.argv),
            "wall_seconds": time.time() - start,
            "git_commit": git_commit(),
            "data": {"cache": shown(args.cache), "version": cache.manifest.get("version")},
        }
    )
    return result


def parse_args(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    p = argparse.ArgumentParser(prog="python -m core.control_eval", description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", type=Path, required=True)
    p.add_argument("--split", default="test")
    p.add_argument("--cache", type=Path, default=REPO / "cache" / "dataset")
    p.add_argument("--evaluator", type=Path, default=REPO / "core" / "weights" / "evaluator")
    p.add_argument("--no-realism", action="store_true", help="skip the evaluator (FID, R-precision)")
    p.add_argument("--no-pairs", action="store_true", help="skip the two-person recursion")
    p.add_argument("--max-clips", type=int, default=16, help="single-person test clips")
    p.add_argument("--steps", type=int, default=20, help="DDIM steps (the paper: 50)")
    p.add_argument("--seeds", type=int, default=2, help="generation seeds (the CIs are over these)")
    p.add_argument("--seed", type=int, default=0, help="base seed: clip choice, crops, generation")
    p.add_argument("--guidance", type=float, help="classifier-free guidance (default: the checkpoint's)")
    p.add_argument("--strength", type=float, default=1.0, help="SamplerSettings.control_strength")
    p.add_argument("--batch-size", type=int, default=16, help="R-precision batch (capped at the clips)")
    p.add_argument("--threads", type=int, default=1, help="CPU threads for torch")
    p.add_argument("--out", type=Path, default=REPO / "docs" / "CONTROL.md")
    p.add_argument("--json", type=Path, help="default: control.json beside --out")
    args = p.parse_args(argv)
    args.argv = argv
    if args.json is None:
        args.json = args.out.with_name("control.json")
    return args


def write(result: dict, out: Path, json_path: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(result, indent=2, default=float) + "\n", encoding="utf-8")
    out.write_text(build_report(result), encoding="utf-8")


def main(argv=None) -> int:
    args = parse_args(argv)
    result = run(args)
    write(result, args.out, args.json)
    print(build_report(result))
    print(f"wrote {args.out} and {args.json} in {result['wall_seconds'] / 60:.1f} min", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
