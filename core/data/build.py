"""Build the dataset cache: BVH -> 22 joints in metres at 30 fps -> 262-d features, split by clip.

The cache is one folder: ``features.safetensors`` (all frames, [N, 262] float32, plus the
normaliser's mean/std) and ``manifest.json`` (clips, texts, splits, sources, licences, synthetic
pairs, statistics). Each clip is stored in its own canonical frame; a real pair is stored in its
lead person's frame. Per-clip results are kept in ``parts/`` so an interrupted build resumes.
"""

from __future__ import annotations

import hashlib
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from safetensors.numpy import load_file, save_file

from .. import given, joint_maps, layout, motion
from . import captions, interhuman
from .cache import WALK_OVER, ClipEntry, Manifest, SyntheticPair
from .sources import RawClip

CACHE_VERSION = 1
LOCOMOTION = (
    "walk",
    "run",
    "dash",
    "walk-back",
    "walk-left",
    "walk-right",
    "walk-turn-left",
    "walk-turn-right",
)


def _rank(clip_id: str) -> float:
    return int(hashlib.sha1(clip_id.encode()).hexdigest()[:8], 16) / 0xFFFFFFFF


class BuildError(ValueError):
    """The cache cannot be built at all (every file failed); the message lists why."""


def assign_splits(clips: list[ClipEntry]) -> None:
    """Deterministic split by clip, stratified per source: within each source clips are ordered by
    a hash of their id; the first 5 % (at least one) are test, the next 5 % (at least one) val.
    Sources with fewer than five clips go to train whole. Clips of one ``digest`` (identical
    motion) that would fall into different splits all go to train, so no copy of a held-out clip
    is trained on. A clip whose source gave it a split (InterHuman's lists) keeps it."""
    by_source: dict[str, list[ClipEntry]] = {}
    for c in clips:
        if c.split is None:
            by_source.setdefault(c.source, []).append(c)
    for group in by_source.values():
        group.sort(key=lambda c: _rank(c.id))
        n = len(group)
        cut = max(1, round(0.05 * n)) if n >= 5 else 0
        splits: dict[str, set[str]] = {}
        for i, c in enumerate(group):
            c.split = "test" if i < cut else "val" if i < 2 * cut else "train"
            splits.setdefault(c.digest or c.id, set()).add(c.split)
        for c in group:
            if len(splits[c.digest or c.id]) > 1:
                c.split = "train"


# Faster than any human moves (m/s): a clip whose pelvis or any joint goes faster is most likely
# read at the wrong frame rate (a header that lies about its Frame Time).
PLAUSIBLE_PELVIS_SPEED = 12.0
PLAUSIBLE_JOINT_SPEED = 40.0


def load_positions(
    path: Path,
    skip_frames: int = 0,
    joint_map: joint_maps.JointMap | None = None,
    frame_time: float | None = None,
) -> np.ndarray:
    """Any BVH -> [T, 22, 3] metres, Y up, 30 fps (resampled by time). Files of unknown unit are
    scaled to a standing height of ``joint_maps.DEFAULT_HEIGHT``. ``frame_time`` overrides the
    file's header. A file holding NaN or infinite values is refused. An InterHuman ``.npy`` is read
    as it is (the 22 joints, 30 fps)."""
    if Path(path).suffix == ".npy":
        positions = interhuman.load_person(path)[0][skip_frames:].astype(np.float64)
        if not np.isfinite(positions).all():
            raise ValueError(f"{Path(path).name}: it holds NaN or infinite positions")
        return positions
    return given.positions_from_bvh(path, skip_frames, joint_map, frame_time)


def implausible_speed(pos: np.ndarray) -> str | None:
    """Why a clip [T, 22, 3] at 30 fps moves faster than a person can, or None."""
    if len(pos) < 2:
        return None
    pelvis = float(np.linalg.norm(np.diff(pos[:, 0, [0, 2]], axis=0), axis=-1).max()) * layout.FPS
    joint = float(np.linalg.norm(np.diff(pos, axis=0), axis=-1).max()) * layout.FPS
    if pelvis > PLAUSIBLE_PELVIS_SPEED or joint > PLAUSIBLE_JOINT_SPEED:
        return (
            f"moves faster than a person (pelvis {pelvis:.1f} m/s, fastest joint {joint:.1f} m/s at "
            "the file's frame time); if its Frame Time header is wrong, give the right one "
            "(--frame-time, or a .json beside the file)"
        )
    return None


def _part_path(parts: Path, raw: RawClip) -> Path:
    return parts / f"{raw.clip_id}.safetensors"


def process_clip(raw: RawClip, parts: Path) -> Path:
    """Encode one clip (or one synchronised pair) into its part file; skipped if already there."""
    out = _part_path(parts, raw)
    if out.exists():
        return out
    pos = load_positions(raw.path, raw.skip_frames, frame_time=raw.frame_time)
    if raw.partner is not None:
        other = load_positions(raw.partner, raw.skip_frames, frame_time=raw.frame_time)
        n = min(len(pos), len(other))
        # Both people share one scale (the lead's) so their distances stay real.
        lead, follow = motion.encode_pair(pos[:n], other[:n])[:2]
        tensors = {"features": lead, "partner": follow}
    else:
        tensors = {"features": motion.encode(pos)[0]}
    if not all(np.isfinite(v).all() for v in tensors.values()):
        raise ValueError(f"{raw.path.name}: the encoded motion is not finite")
    tmp = out.with_suffix(".tmp")
    save_file({k: np.ascontiguousarray(v, dtype=np.float32) for k, v in tensors.items()}, str(tmp))
    tmp.rename(out)
    return out


def _synthetic_pairs(clips: list[ClipEntry], count: int, seed: int) -> list[SyntheticPair]:
    """Pairs of real single-person clips placed relative to each other, with texts that say how.
    Locomotion walks side by side or follows; gestures face each other at talking distance."""
    rng = np.random.default_rng(seed)
    by_split: dict[str, list[ClipEntry]] = {}
    for c in clips:
        if c.source == "bandai-namco":
            by_split.setdefault(c.split, []).append(c)
    pairs = []
    for split, pool in sorted(by_split.items()):
        n = max(1, int(count * len(pool) / max(1, sum(len(p) for p in by_split.values()))))
        for _ in range(n):
            a, b = (pool[i] for i in rng.choice(len(pool), 2, replace=False))
            moving = a.content in LOCOMOTION or b.content in LOCOMOTION
            arrangement = str(
                rng.choice(["side_by_side", "behind"] if moving else ["facing", "facing", "apart"])
            )
            if arrangement == "facing":
                offset, heading = (
                    (rng.uniform(-0.3, 0.3), rng.uniform(1.0, 2.2)),
                    np.pi + rng.uniform(-0.3, 0.3),
                )
            elif arrangement == "side_by_side":
                offset, heading = (rng.choice([-1, 1]) * rng.uniform(0.8, 1.4), rng.uniform(-0.2, 0.2)), 0.0
            elif arrangement == "behind":
                offset, heading = (rng.uniform(-0.3, 0.3), -rng.uniform(1.5, 2.5)), 0.0
            else:
                angle = rng.uniform(-np.pi, np.pi)
                offset, heading = (3.0 * np.sin(angle), 3.0 * np.cos(angle)), rng.uniform(-np.pi, np.pi)
            pairs.append(
                SyntheticPair(
                    a=a.id,
                    b=b.id,
                    split=split,
                    arrangement=arrangement,
                    offset=[float(offset[0]), float(offset[1])],
                    heading=float(heading),
                    interaction_texts=captions.synthetic_interaction_captions(
                        a.texts[0], b.texts[0], arrangement
                    ),
                    synthetic=True,
                )
            )
    return pairs + _walk_over_pairs(by_split, count // 10, seed + 1)


def _walk_over_pairs(by_split: dict[str, list[ClipEntry]], count: int, seed: int) -> list[SyntheticPair]:
    """Pairs in which a walker ends in front of someone who stays put, placed per crop by
    core.data.sampling (the data has no real approaching pair). Their own generator, so the
    other synthetic pairs are the same with or without them."""
    rng = np.random.default_rng(seed)
    total = max(1, sum(len(p) for p in by_split.values()))
    pairs = []
    for split, pool in sorted(by_split.items()):
        walkers = [c for c in pool if c.content == "walk"]
        stayers = [c for c in pool if c.content not in LOCOMOTION]
        if not walkers or not stayers:
            continue
        for _ in range(max(1, int(count * len(pool) / total))):
            a = stayers[int(rng.integers(len(stayers)))]
            b = walkers[int(rng.integers(len(walkers)))]
            pairs.append(
                SyntheticPair(
                    a=a.id,
                    b=b.id,
                    split=split,
                    arrangement=WALK_OVER,
                    offset=[float(rng.uniform(-0.25, 0.25)), float(rng.uniform(0.8, 1.2))],
                    heading=float(rng.uniform(-np.pi / 3, np.pi / 3)),
                    interaction_texts=captions.walk_over_captions(a.texts[0]),
                    texts_b=list(captions.WALK_OVER_TEXTS),
                    synthetic=True,
                )
            )
    return pairs


def build(
    raws: list[RawClip],
    out_dir: Path,
    workers: int = 2,
    synthetic_pairs: int = 3000,
    seed: int = 0,
    progress=None,
) -> Manifest:
    """Build (or resume) the cache in ``out_dir``; returns the manifest."""
    start = time.time()
    out_dir.mkdir(parents=True, exist_ok=True)
    parts = out_dir / "parts"
    parts.mkdir(exist_ok=True)
    todo = [r for r in raws if not _part_path(parts, r).exists()]
    failures = {}
    if todo:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = {pool.submit(process_clip, r, parts): r for r in todo}
            for i, fut in enumerate(futures):
                try:
                    fut.result()
                except Exception as exc:  # a broken file is reported, not fatal
                    failures[futures[fut].clip_id] = f"{type(exc).__name__}: {exc}"
                if progress:
                    progress(i + 1, len(todo))

    blocks, clips, cursor, warnings = [], [], 0, {}
    for raw in raws:
        part = _part_path(parts, raw)
        if not part.exists():
            failures.setdefault(raw.clip_id, "could not be read")
            continue
        tensors = load_file(str(part))
        feats = tensors["features"]
        if len(feats) < layout.MIN_CLIP_FRAMES - 1:
            failures[raw.clip_id] = (
                f"too short: {len(feats) + 1} frames at 30 fps, at least {layout.MIN_CLIP_FRAMES} are needed"
            )
            continue
        why = implausible_speed(motion.positions_from_features(feats))
        if why:
            warnings[raw.clip_id] = why
        entry = ClipEntry(
            id=raw.clip_id,
            source=raw.source,
            file=str(raw.path.name),
            start=cursor,
            frames=len(feats),
            texts=raw.texts,
            licence=raw.licence,
            synthetic=False,
            # Identical motions (one file copied under two names) must share a split.
            digest=hashlib.sha1(np.ascontiguousarray(feats).tobytes()).hexdigest()[:16],
            split=raw.split,
        )
        if raw.source == "bandai-namco":
            entry.content = raw.clip_id.split("_")[1]
        blocks.append(feats)
        cursor += len(feats)
        if "partner" in tensors:
            entry.partner_start = cursor
            entry.partner_texts = raw.partner_texts
            entry.interaction_texts = raw.interaction_texts
            blocks.append(tensors["partner"])
            cursor += len(feats)
        clips.append(entry)

    if not clips:
        reasons = "; ".join(f"{k}: {v}" for k, v in failures.items()) or "no clips were given"
        raise BuildError(f"no usable clip, so no cache was written ({reasons})")
    assign_splits(clips)
    features = np.concatenate(blocks).astype(np.float32)
    train_rows = [
        features[start : start + c.frames]
        for c in clips
        if c.split == "train"
        for start in (c.start, c.partner_start)
        if start is not None
    ]
    norm = motion.Normalizer.fit(train_rows)
    save_file(
        {"features": features, "mean": norm.mean, "std": norm.std}, str(out_dir / "features.safetensors")
    )
    manifest = Manifest(
        version=CACHE_VERSION,
        fps=layout.FPS,
        clips=clips,
        synthetic_pairs=_synthetic_pairs(clips, synthetic_pairs, seed),
        failures=failures,
        warnings=warnings,
        licences=sorted({c.licence for c in clips}),
        build_seconds=round(time.time() - start, 1),
    )
    manifest.statistics = statistics(manifest)
    manifest.save(out_dir / "manifest.json", indent=1)
    return manifest


def statistics(manifest: Manifest) -> dict:
    """Clips, minutes and frames per source and split (pairs count both people's frames)."""
    table: dict = {}
    for c in manifest.clips:
        people = 2 if c.is_pair else 1
        row = table.setdefault(c.source, {}).setdefault(c.split, {"clips": 0, "frames": 0, "minutes": 0.0})
        row["clips"] += 1
        row["frames"] += c.frames * people
        row["minutes"] = round(row["frames"] / layout.FPS / 60, 2)
    synth: dict = {}
    for p in manifest.synthetic_pairs:
        synth[p.split] = synth.get(p.split, 0) + 1
    table["synthetic-pairs"] = {k: {"pairs": v} for k, v in sorted(synth.items())}
    return table
