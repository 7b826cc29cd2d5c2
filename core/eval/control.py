"""How closely generated people follow a pelvis path, and what it costs.

Held-out test clips give the targets: each single-person test clip (cropped to at most 10 s, in the
crop's canonical frame) is generated from its first caption with its OWN real pelvis ground path
(x, z) as the control, once on every frame ("path") and once on 5 evenly spaced way-points
("waypoints"). Settings: no control, explicit guidance only, implicit guidance only (the trained
control branch; only where the checkpoint has one) and both. Every setting of one clip and seed
starts from the same noise, so differences against "no control" are paired.

Per setting: the pelvis ground error on the controlled frames (core.eval.metrics.pelvis_path_error:
mean in cm, share of controlled frames beyond 20 / 50 cm, share of sequences with any frame beyond
them), foot skating (core.eval.metrics.foot_skating_ratio) and its paired change against no control,
and realism through the single-person evaluator (core.eval.network): FID against the real test clips,
R-precision top-3 of the clip captions, the embedding distance to the real clip and the embedding
shift against the uncontrolled generation. Values are means over ``--seeds`` generation seeds with
95 % intervals (1.96·std/√n) over them; the clip set is the same for every seed.

Two people: the salsa test pair (or a synthetic test pair when the split has no real one) in the
lead's canonical frame; person 1 follows its real path, person 2 its own while conditioned on
person 1 (FreeMotion's recursion). For every controlled setting the scene is generated again with
person 2 uncontrolled, and person 1 must come out bit-identical.

``python -m core.tools.control_eval`` writes it to ``--out`` (docs/CONTROL.md) and ``--json``
(docs/control.json).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, replace

import numpy as np

from .. import generate, integrity, motion
from ..data.sampling import MAX_FEATURE_FRAMES
from ..provenance import git_commit
from ..scene import SamplerSettings
from . import metrics
from .command import outputs, parse, parser, report_head, sha256, shown, start_run
from .metrics import retrieval_metrics
from .network import load_evaluators, weight_paths
from .results import (
    CheckpointInfo,
    ClipError,
    ClipInfo,
    ControlEvaluatorInfo,
    ControlResult,
    ControlSettings,
    DataInfo,
    GenerationTime,
    Goal,
    PairResult,
    aggregate,
)
from .runner import Column, Runner, features_of, markdown_table, replication_seed
from .samples import (
    Clip,
    Pair,
    SampleSource,
    held_out_clips,
    held_out_pair,
    single_people,
)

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


def goal(rows: dict[str, dict], setting: str) -> Goal:
    """The goal on one variant's aggregated rows: ``setting``'s mean pelvis error at most GOAL_CM and
    its mean foot-skating change against no control at most GOAL_SKATING."""
    stats = rows.get(setting)
    if stats is None:
        return Goal(setting, met=False, why="not evaluated")
    err, delta = stats["pelvis_cm"], stats["skating_delta"]
    pelvis_ok, skating_ok = bool(err.mean <= GOAL_CM), bool(delta.mean <= GOAL_SKATING)
    return Goal(
        setting,
        pelvis_cm=err.mean,
        pelvis_cm_ci=err.ci,
        pelvis_ok=pelvis_ok,
        skating_delta=delta.mean,
        skating_delta_ci=delta.ci,
        skating_ok=skating_ok,
        met=pelvis_ok and skating_ok,
    )


# --- generation ------------------------------------------------------------------------------------------


def follow(
    runner: Runner,
    texts: list[str],
    frames: int,
    paths: list[np.ndarray | None],
    seeds: list[int],
    setting: str,
    interaction: str = "",
) -> list[np.ndarray]:
    """Joints [frames, 22, 3] per person under ``setting``; ``paths`` as PersonSpec.path (None:
    free); under "none" every path is dropped."""
    if setting == "none":
        paths = [None] * len(texts)
    return runner.scene(texts, frames, seeds, setting, interaction, paths, SETTINGS[setting])


def person(runner: Runner, text: str, frames: int, path: np.ndarray | None, seed: int, setting: str):
    return follow(runner, [text], frames, [path], [seed], setting)[0]


@dataclass
class SeedRun:
    """One seed over every clip: metrics per variant and setting, and every clip's error."""

    rows: dict[str, dict[str, dict[str, float]]]
    per_clip: list[ClipError]


def single_replication(
    rep_seed: int,
    clips: list[Clip],
    runner: Runner,
    settings: list[str],
    evaluator=None,
    reference_emb: np.ndarray | None = None,
    batch_size: int = 16,
    progress=None,
) -> SeedRun:
    """One seed over every clip: metrics per variant and setting, and every clip's error."""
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
        joints["none"].append(person(runner, c.text, c.frames, None, seed, "none"))
        for v in VARIANTS:
            target = masked_path(c.path, masks[v][i])
            for s in controlled:
                joints[(v, s)].append(person(runner, c.text, c.frames, target, seed, s))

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
                    ClipError(
                        v, s, c.key, c.frames, 100.0 * err.mean_error, 100.0 * err.max_error, float(sk[i])
                    )
                )
    return SeedRun(rows, per_clip)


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
        joints[s] = follow(runner, texts, T, list(pair.paths), seeds, s, pair.interaction)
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
            free2 = follow(runner, texts, T, [pair.paths[0], None], seeds, s, pair.interaction)
            row["p1_identical"] = float(np.array_equal(free2[0], js[0]))
            row["p2_moved_by_control"] = float(not np.array_equal(free2[1], js[1]))
        out[s] = row
    return out


# --- the report ------------------------------------------------------------------------------------------


def single_columns(bs: int) -> list[Column]:
    cols = [Column("pelvis_cm", "Pelvis err (cm) ↓", 2), Column("max_cm", "Max (cm)", 1)]
    for th in THRESHOLDS:
        cols.append(Column(f"frame_fail@{th:g}", f"Frames > {100 * th:.0f} cm", 3))
    for th in THRESHOLDS:
        cols.append(Column(f"sequence_fail@{th:g}", f"Seqs > {100 * th:.0f} cm", 3))
    cols += [
        Column("foot_skating", "Foot skating ↓", 3),
        Column("skating_delta", "Δ skating vs none", 3),
        Column("fid", "FID ↓", 2),
        Column("top3", f"R-prec top3 @{bs} ↑", 3),
        Column("emb_to_real", "Emb. dist to real ↓", 3),
        Column("emb_shift", "Emb. shift vs none", 3),
    ]
    return cols + [Column(key, header, 1) for key, header in integrity.BODY_COLUMNS]


PAIR_COLUMNS = [
    Column("p1_pelvis_cm", "P1 pelvis err (cm)", 2),
    Column("p1_frame_fail@0.2", "P1 frames > 20 cm", 3),
    Column("p2_pelvis_cm", "P2 pelvis err (cm)", 2),
    Column("p2_frame_fail@0.2", "P2 frames > 20 cm", 3),
    Column("p2_frame_fail@0.5", "P2 frames > 50 cm", 3),
    Column("p1_foot_skating", "P1 skating", 3),
    Column("p2_foot_skating", "P2 skating", 3),
    Column("p2_skating_delta", "P2 Δ skating", 3),
    Column("p1_identical", "P1 bit-identical without P2's path", 2),
    Column("p2_pelvis_speed", "P2 max pelvis (m/s)", 1),
    Column("p2_facing_deg", "P2 facing vs travel (°)", 1),
]


def _goal_line(g: Goal, label: str) -> str:
    if g.pelvis_cm is None:
        return f"- {label}: {g.setting} not evaluated."
    verdict = "**met**" if g.met else "**not met**"
    return (
        f"- {label} ({g.setting}): mean pelvis error {g.pelvis_cm:.2f} ± {g.pelvis_cm_ci:.2f} cm "
        f"({'≤' if g.pelvis_ok else '>'} {GOAL_CM:g} cm), foot-skating change "
        f"{g.skating_delta:+.3f} ± {g.skating_delta_ci:.3f} "
        f"({'≤' if g.skating_ok else '>'} {GOAL_SKATING:g}): {verdict}."
    )


def build_report(result: ControlResult) -> str:
    """docs/CONTROL.md from the result (also written as docs/control.json)."""
    r = result
    st = r.settings
    bs = st.batch_size_used
    cache = r.data.cache if r.data is not None else "a cache in memory"
    lines = [
        *report_head("Spatial control: following a pelvis path", "core/tools/control_eval.py", r),
        f"- Checkpoint: `{r.checkpoint.path}`, sha256 `{r.checkpoint.sha256}` (stage "
        f"{r.checkpoint.stage}, {r.checkpoint.steps} training steps, control branch: "
        f"{'yes' if r.checkpoint.control_branch else 'no'}).",
        f"- Evaluator: {r.evaluator.text}.",
        f"- Data: `{cache}` (git commit {r.git_commit or '?'}), split `{st.split}`: "
        f"{st.clips} single-person clips "
        f"(seeded choice, seed {st.seed}, of {st.available} usable; {st.skipped_short} shorter than "
        f"{generate.MIN_FRAMES} frames left out), each cropped to at most {MAX_FEATURE_FRAMES} frames "
        f"({st.mean_frames:.0f} on average) in the crop's canonical frame; prompt = the clip's first "
        "caption; target = the clip's own real pelvis ground path (x, z).",
        f"- Variants: `path` controls every frame; `waypoints` controls {WAYPOINTS} evenly spaced frames "
        "(first and last included); errors are measured on the controlled frames only.",
        f"- Sampling: {st.sampler}, guidance {st.guidance}, control strength "
        f"{st.strength}; "
        f"{st.seeds} generation seeds {st.seed_list} (clip i of a seed uses seed + 17·i; every setting "
        "of a clip starts from the same noise). Values are mean ± 1.96·std/√n over the seeds "
        "(generation randomness only: the clip set is fixed).",
        f"- Generation time: {r.timing_text}.",
        "",
        r.branch_note,
        "",
        "## Goal",
        "",
        f"Mean pelvis error ≤ {GOAL_CM:g} cm with both guidances, and the foot-skating ratio raised by at "
        f"most {GOAL_SKATING:g} against no control.",
        "",
        _goal_line(r.goal["path"], "Every frame"),
        _goal_line(r.goal["waypoints"], f"{WAYPOINTS} way-points"),
        "",
        "## One person",
        "",
        "Foot skating: share of frame transitions in which a grounded toe slides (GMD/OmniControl "
        "definition, core.eval.metrics). Δ skating is paired per clip and seed against no control. The last "
        "five columns judge the whole body (core.integrity): mean |bone length − skeleton|, the lowest "
        "joint's height on the median frame, the fastest pelvis and joint over 0.1 s, and the hips' "
        "facing against the direction of travel where the person moves. Explicit guidance ends with "
        "the pelvis on the path by construction (its last iterations translate the body onto it), so a "
        "0.00 cm error says nothing about the body: these columns and Δ skating do. Realism "
        f"through the single-person evaluator: FID against all {r.evaluator.reference} real "
        f"test people (6× embeddings; few samples, so biased upwards: compare rows), R-precision top-3 "
        f"in batches of {bs} (chance {min(3, bs) / max(bs, 1):.3f}), embedding distance to the real "
        "clip, and embedding shift against the uncontrolled generation of the same clip and seed.",
        "",
    ]
    for v, label in VARIANTS.items():
        lines += [f"### Control on {label} (`{v}`)", ""]
        rows = dict(r.aggregate[v])
        if v == "path" and REAL in r.aggregate:
            rows[REAL] = r.aggregate[REAL]
        lines += [markdown_table(rows, single_columns(bs), "Setting"), ""]
    lines += ["## Two people", ""]
    if r.pair is None:
        lines += ["The split holds no pair; not evaluated.", ""]
    else:
        p = r.pair
        lines += [
            f"{'Real' if p.real else 'Synthetic'} test pair `{p.key}` ({p.frames} frames), texts "
            f"{p.texts[0]!r} / {p.texts[1]!r}, interaction {p.interaction!r}. Person 1 follows its "
            "real pelvis path, person 2 its own while conditioned on person 1 (both on every frame). The "
            "last column regenerates each controlled scene with person 2 uncontrolled: 1.00 means "
            "person 1 came out bit-identical in every seed.",
            "",
            markdown_table(p.aggregate, PAIR_COLUMNS, "Setting"),
            "",
            p.identity_text,
            "",
        ]
    return "\n".join(lines)


# --- the run ---------------------------------------------------------------------------------------------


def evaluate_control(
    generator, cache, evaluators=None, *, split="test", max_clips=16, steps=20, seeds=2, seed=0,
    guidance=None, strength=1.0, batch_size=16, pairs=True, log=None, eta=None, quality=False,
) -> ControlResult:  # fmt: skip
    """Everything but the files: the result that docs/control.json holds."""
    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    start = time.time()
    has_branch = bool(generator.model.has_control_branch)
    settings = list(SETTINGS) if has_branch else ["none", "explicit"]
    guidance = guidance if guidance is not None else generator.checkpoint.config.cfg_scale
    runner = Runner(generator, steps, guidance, strength, eta, quality=quality)
    clips, skipped = held_out_clips(cache, split, max_clips, seed)
    if not clips:
        raise ValueError(f"no usable single-person clips in split {split!r}")
    evaluator = reference_emb = None
    if evaluators is not None:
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
    agg = {v: {s: aggregate([rep.rows[v][s] for rep in reps]) for s in settings} for v in VARIANTS}
    bs = min(batch_size, len(clips))
    real = real_row(clips, evaluator, reference_emb, batch_size, np.random.default_rng(rep_seeds[0] + 5))
    agg[REAL] = aggregate([real])
    # The goal is checked on what a user gets: the product's default settings.
    product = SamplerSettings()
    target = "both" if has_branch and product.implicit_control and product.explicit_control else "explicit"
    result = ControlResult(
        date=time.strftime("%Y-%m-%d %H:%M"),
        command="core.eval.control.evaluate_control(...)",
        checkpoint=CheckpointInfo(
            shown(generator.path),
            sha256(generator.path, 64),
            meta.get("stage"),
            meta.get("steps"),
            has_branch,
        ),
        evaluator=ControlEvaluatorInfo(
            "given by the caller" if evaluator is not None else "not used; realism columns left out",
            None if reference_emb is None else len(reference_emb),
        ),
        settings=ControlSettings(
            split=split,
            clips=len(clips),
            available=len(single_people(cache, split)),
            skipped_short=skipped,
            mean_frames=float(np.mean([c.frames for c in clips])),
            steps=runner.settings().steps,
            sampler=runner.described(),
            guidance=guidance,
            strength=strength,
            seeds=seeds,
            seed=seed,
            seed_list=rep_seeds,
            batch_size=batch_size,
            batch_size_used=bs,
            settings=settings,
            waypoints=WAYPOINTS,
            thresholds_m=list(THRESHOLDS),
        ),
        clips=[ClipInfo(c.key, c.frames, c.text) for c in clips],
        aggregate=agg,
        replications=[rep.rows for rep in reps],
        per_clip=[replace(row, seed=rs) for rep, rs in zip(reps, rep_seeds) for row in rep.per_clip],
        goal={v: goal(agg[v], target) for v in VARIANTS},
        goal_setting=target,
        branch_note=(
            "The checkpoint has a control branch: all four settings are evaluated; the goal is "
            f"checked on `{target}`, the product's default (SamplerSettings)."
            if has_branch
            else "**This checkpoint has no control branch: implicit guidance cannot be evaluated, so the "
            "`implicit` and `both` rows are absent; with this checkpoint `both` is exactly `explicit` "
            "(generate() ignores implicit control without a branch), so the goal is checked on `explicit`.**"
        ),
    )
    pair = held_out_pair(cache, split, seed) if pairs else None
    if pair is not None:
        prs = []
        for r, rs in enumerate(rep_seeds):
            log(f"seed {r + 1}/{seeds} two people {pair.key} | {(time.time() - start) / 60:.1f} min")
            prs.append(pair_replication(rs, pair, runner, settings))
        result.pair = pair_result(pair, prs, settings)
    result.timing = {s: GenerationTime(t.seconds, t.clips) for s, t in runner.timers.items()}
    result.timing_text = ", ".join(
        f"{s} {t.per_clip():.2f} s per person-clip ({t.clips})" for s, t in runner.timers.items()
    )
    result.wall_seconds = time.time() - start
    return result


def pair_result(pair: Pair, prs: list[dict], settings: list[str]) -> PairResult:
    """The two-person rows over seeds, and whether person 1 stayed bit-identical in every one."""
    identical = all(p[s]["p1_identical"] == 1.0 for p in prs for s in settings if s != "none")
    moved = all(p[s]["p2_moved_by_control"] == 1.0 for p in prs for s in settings if s != "none")
    return PairResult(
        key=pair.key,
        real=pair.real,
        frames=pair.frames,
        texts=list(pair.texts),
        interaction=pair.interaction,
        aggregate={s: aggregate([p[s] for p in prs]) for s in settings},
        replications=prs,
        person1_identical=identical,
        person2_changed=moved,
        identity_text=(
            f"Person 1 bit-identical with and without person 2's path in every controlled setting "
            f"and seed: **{'yes' if identical else 'NO'}**; person 2's control changed person 2 in "
            f"every one: {'yes' if moved else 'no'}."
        ),
    )


# evaluate_control's options that the command line gives under the same names
RUN_OPTIONS = (
    "split", "max_clips", "steps", "seeds", "seed", "guidance", "strength", "batch_size", "eta", "quality"
)  # fmt: skip


def run(args, log=None) -> ControlResult:
    """The whole evaluation of ``args`` (core.tools.control_eval's command line)."""
    log, start, cache, generator = start_run(args, log)
    evaluators, info = None, ControlEvaluatorInfo("not used (--no-realism)", None)
    if not args.no_realism:
        try:
            evaluators = load_evaluators(args.evaluator)
            w, _ = weight_paths(args.evaluator)
            info = ControlEvaluatorInfo("", None, shown(w), sha256(w, 64), evaluators.metadata.get("steps"))
            info.text = f"`{info.path}` (sha256 `{info.sha256[:12]}`, single-person variant)"
        except (FileNotFoundError, ValueError) as exc:
            info = ControlEvaluatorInfo(f"not available ({exc}); realism columns left out", None)
            log(info.text)
    options = {k: getattr(args, k) for k in RUN_OPTIONS}
    result = evaluate_control(generator, cache, evaluators, pairs=not args.no_pairs, log=log, **options)
    info.reference = result.evaluator.reference
    result.evaluator = info
    result.command = "python -m core.tools.control_eval " + " ".join(args.argv)
    result.wall_seconds = time.time() - start
    result.git_commit = git_commit()
    result.data = DataInfo(shown(args.cache), cache.manifest.version)
    return result


def parse_args(argv=None):
    """The command line of ``python -m core.tools.control_eval``."""
    p = parser("python -m core.tools.control_eval", __doc__)
    p.add_argument("--no-realism", action="store_true", help="skip the evaluator (FID, R-precision)")
    p.add_argument("--no-pairs", action="store_true", help="skip the two-person recursion")
    p.add_argument("--max-clips", type=int, default=16, help="single-person test clips")
    p.add_argument("--seeds", type=int, default=2, help="generation seeds (the CIs are over these)")
    p.add_argument("--seed", type=int, default=0, help="base seed: clip choice, crops, generation")
    p.add_argument("--strength", type=float, default=1.0, help="SamplerSettings.control_strength")
    p.add_argument("--batch-size", type=int, default=16, help="R-precision batch (capped at the clips)")
    outputs(p, "CONTROL.md", "control.json")
    return parse(p, argv)
