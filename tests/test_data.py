"""The dataset pipeline: BVH folder -> cache -> training samples, and IK accuracy on real clips."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from core import bvh, layout, motion
from core.data import build, dataset, sources
from core.data.cache import Cache, ClipEntry, Manifest
from core.rotations import axis_angle_to_matrix
from tests.conftest import REPO


def write_walk(path, frames=120, fps=60.0, seed=0, heading=0.0):
    """A smooth synthetic walk on the canonical skeleton, written as BVH (centimetres)."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / fps
    base = rng.normal(size=(22, 3)) * 0.15
    swing = np.sin(2 * np.pi * 1.0 * t)[:, None, None] * rng.normal(size=(1, 22, 3)) * 0.2
    rot = axis_angle_to_matrix(base[None] + swing)
    rot[:, 0] = axis_angle_to_matrix(np.array([0.0, heading, 0.0]))
    root = np.stack([np.zeros(frames), np.full(frames, 0.95), 1.2 * t], -1)
    clip = bvh.canonical_clip(rot, root, fps=fps)
    bvh.write(path, clip)
    return path


@pytest.fixture(scope="module")
def user_cache(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bvh")
    for i in range(6):
        write_walk(folder / f"walk_{i}.bvh.gz", seed=i, heading=0.5 * i)
    (folder / "walk_0.txt").write_text("a person walks forward\nsomeone walks ahead\n")
    raws = sources.folder_source(folder, licence="test fixture")
    lead, follow = write_walk(folder / "pair_a.bvh", seed=10), write_walk(folder / "pair_b.bvh", seed=11)
    raws = [r for r in raws if not r.clip_id.startswith("user_pair")]
    raws.append(
        sources.RawClip(
            "pair", "user", lead, ["the lead walks"], "test fixture", partner=follow,
            partner_texts=["the follower walks"], interaction_texts=["two people walk together"],
        )
    )  # fmt: skip
    out = tmp_path_factory.mktemp("cache")
    manifest = build.build(raws, out, workers=1, synthetic_pairs=0)
    return out, manifest, raws


def test_cache_holds_every_clip_resampled_by_time(user_cache):
    out, manifest, raws = user_cache
    assert len(manifest.clips) == len(raws)
    cache = Cache.load(out)
    walk = next(c for c in manifest.clips if c.id == "user_walk_0")
    # 120 frames at 60 fps = 2 s -> 60 frames at 30 fps -> 59 feature rows.
    assert walk.frames == 59
    assert walk.texts == ["a person walks forward", "someone walks ahead"]
    assert cache.features.shape[1] == layout.FEATURE_DIM
    assert cache.normalizer.mean.shape == (layout.FEATURE_DIM,)
    assert {c.split for c in manifest.clips} <= {"train", "val", "test"}
    assert json.loads((out / "manifest.json").read_text())["licences"] == ["test fixture"]


def test_clips_are_canonical_walks_in_metres(user_cache):
    out, manifest, _ = user_cache
    cache = Cache.load(out)
    for c in manifest.clips:
        pos = motion.positions_from_features(cache.clip(c))
        assert np.allclose(pos[0, 0, [0, 2]], 0, atol=1e-5)
        assert np.allclose(motion.facing(pos[0]), [0, 0, 1], atol=1e-5)
        assert abs(pos[..., 1].min()) < 1e-5
        travelled = np.linalg.norm(pos[-1, 0, [0, 2]] - pos[0, 0, [0, 2]])
        assert 2.0 < travelled < 2.5  # 1.2 m/s for ~1.97 s


def test_the_typed_manifest_reads_and_writes_the_json_exactly(user_cache):
    out, _, _ = user_cache
    written = json.loads((out / "manifest.json").read_text())
    assert Manifest.from_json(written).to_json() == written
    assert list(Manifest.from_json(written).to_json()["clips"][0]) == list(written["clips"][0])
    pair = next(c for c in written["clips"] if "partner_start" in c)
    assert ClipEntry.from_json(pair).is_pair and not ClipEntry.from_json(written["clips"][0]).is_pair
    with pytest.raises(ValueError, match=r"unknown \['partner'\]"):
        ClipEntry.from_json({**pair, "partner": 3})
    with pytest.raises(ValueError, match=r"missing \['frames'\]"):
        ClipEntry.from_json({k: v for k, v in pair.items() if k != "frames"})


def test_the_committed_cache_manifest_reads_back_unchanged():
    path = REPO / "cache" / "dataset" / "manifest.json"
    if not path.exists():
        pytest.skip("no dataset cache (python -m core.tools.data build)")
    written = json.loads(path.read_text())
    assert json.dumps(Manifest.from_json(written).to_json()) == json.dumps(written)


def test_build_resumes_from_its_parts(user_cache, tmp_path):
    out, _, raws = user_cache
    stamps = {p: p.stat().st_mtime_ns for p in (out / "parts").iterdir()}
    build.build(raws, out, workers=1, synthetic_pairs=0)
    assert {p: p.stat().st_mtime_ns for p in (out / "parts").iterdir()} == stamps


def test_splits_are_deterministic_and_stratified():
    def entry(clip_id: str, source: str) -> ClipEntry:
        return ClipEntry(id=clip_id, source=source, start=0, frames=1, texts=[])

    clips = [entry(f"clip_{i}", "a") for i in range(40)] + [entry("x", "b")]
    build.assign_splits(clips)
    again = [dataclasses.replace(c) for c in clips]
    build.assign_splits(again)
    assert [c.split for c in clips] == [c.split for c in again]
    a = [c.split for c in clips if c.source == "a"]
    assert a.count("test") == 2 and a.count("val") == 2
    assert clips[-1].split == "train"


def test_single_samples_are_recanonicalised_crops(user_cache):
    out, _, _ = user_cache
    cache = Cache.load(out)
    data = dataset.SingleMotionDataset(cache, "train", max_frames=30, seed=1)
    for i in range(len(data)):
        s = data[i]
        pos = motion.positions_from_features(s["motion"])
        assert len(s["motion"]) <= 30
        assert np.allclose(pos[0, 0, [0, 2]], 0, atol=1e-5)
        assert np.allclose(motion.facing(pos[0]), [0, 0, 1], atol=1e-5)
        vel = s["motion"][:, layout.VELOCITIES].reshape(-1, 22, 3)
        assert np.allclose(vel[:-1], pos[1:] - pos[:-1], atol=1e-5)


def test_crops_from_the_start_begin_where_the_clip_does():
    from core.data.sampling import crop

    assert crop(np.random.default_rng(3), 200, 80, 1.0) == slice(0, 80)
    rng = np.random.default_rng(0)
    starts = [crop(rng, 200, 80, 0.5).start for _ in range(2000)]
    assert 0.45 < np.mean(np.array(starts) == 0) < 0.56  # half from the start, the rest anywhere
    assert len(set(starts)) > 60
    # Off, the windows are the ones drawn before the option existed (same random stream).
    a, b = np.random.default_rng(5), np.random.default_rng(5)
    assert [crop(a, 200, 80) for _ in range(50)] == [
        slice(s, s + 80) for s in (int(b.integers(0, 121)) for _ in range(50))
    ]
    assert crop(np.random.default_rng(0), 50, 80, 1.0) == slice(0, 50)  # a short clip: all of it


def test_single_samples_can_start_where_the_clip_does(user_cache):
    out, _, _ = user_cache
    cache = Cache.load(out)
    data = dataset.SingleMotionDataset(cache, "val", max_frames=30, seed=1, from_start=1.0)
    entry, partner, _ = data.items[0]
    (first,) = motion.recanonicalize(cache.clip(entry, partner)[:30])
    np.testing.assert_allclose(data[0]["motion"], first, atol=1e-6)
    with pytest.raises(ValueError, match="from_start"):
        dataset.SingleMotionDataset(cache, "val", from_start=1.5)


def test_pair_samples_keep_the_real_distance(user_cache):
    out, _, _ = user_cache
    cache = Cache.load(out)
    entry = next(c for c in cache.manifest.clips if c.is_pair)
    entry.split = "train"  # the one pair may have drawn any split
    data = dataset.PairMotionDataset(cache, "train", max_frames=40, seed=2)
    a, b = cache.clip(entry), cache.clip(entry, partner=True)
    real = np.linalg.norm(
        motion.positions_from_features(a)[:, 0, [0, 2]] - motion.positions_from_features(b)[:, 0, [0, 2]],
        axis=-1,
    )
    for i in range(8):
        s = data[i]
        d = np.linalg.norm(
            motion.positions_from_features(s["motion"])[:, 0, [0, 2]]
            - motion.positions_from_features(s["cond"])[:, 0, [0, 2]],
            axis=-1,
        )
        assert real.min() - 1e-4 <= d.min() and d.max() <= real.max() + 1e-4
        assert s["interaction"] == "two people walk together"
        assert s["text"] in ("the lead walks", "the follower walks")
    batch = dataset.collate([data[i] for i in range(3)], cache.normalizer)
    assert batch["cond"].shape[:2] == (3, 1) and batch["cond_mask"].shape == batch["cond"].shape[:3]


@pytest.mark.slow
def test_real_clips_encode_decode_and_ik_error_per_source(shared_data):
    raws = sources.shared_sources(shared_data)
    by_source: dict[str, list] = {}
    for r in raws:
        by_source.setdefault(r.source, []).append(r)
    report = {}
    for source, group in by_source.items():
        errors = []
        for raw in group[:: max(1, len(group) // 6)][:6]:
            pos = build.load_positions(raw.path, raw.skip_frames)[:600]
            feats, frame = motion.encode(pos)
            canon = frame.to_canonical(pos)[:-1]
            assert np.abs(motion.positions_from_features(feats) - canon).max() < 1e-5  # positions exact
            dec = motion.decode(feats)
            fk = motion.forward_kinematics(dec.rotations, dec.positions[:, 0], dec.offsets)
            errors.append(np.linalg.norm(fk - dec.positions, axis=-1))
        err = np.concatenate([e.ravel() for e in errors])
        report[source] = (err.mean() * 100, err.max() * 100)
        assert err.mean() < 0.01, f"{source}: mean FK error {err.mean() * 100:.2f} cm"
    print(
        "\nIK->FK error per source (cm, mean / max):",
        {k: f"{m:.3f} / {x:.3f}" for k, (m, x) in report.items()},
    )


# --- bad input in a user's folder: every file kept or listed with its reason ------------------------


def _build_folder(folder, out, **kwargs):
    return build.build(sources.folder_source(folder, **kwargs), out, workers=1, synthetic_pairs=0)


def test_files_of_one_name_in_two_folders_stay_two_clips(tmp_path):
    for sub, seed in (("a", 1), ("b", 2)):
        (tmp_path / "in" / sub).mkdir(parents=True)
        write_walk(tmp_path / "in" / sub / "walk.bvh", seed=seed)
    manifest = _build_folder(tmp_path / "in", tmp_path / "cache")
    assert sorted(c.id for c in manifest.clips) == ["user_a__walk", "user_b__walk"]


def test_nan_and_too_short_files_are_listed_and_left_out(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    for i in range(3):
        write_walk(folder / f"walk_{i}.bvh", seed=i)
    text = write_walk(folder / "broken.bvh", seed=5).read_text().splitlines()
    text[-3] = " ".join(["nan"] * len(text[-3].split()))
    (folder / "broken.bvh").write_text("\n".join(text) + "\n")
    write_walk(folder / "short.bvh", frames=20, fps=60.0)  # 10 frames at 30 fps
    out = tmp_path / "cache"
    manifest = _build_folder(folder, out)
    assert sorted(c.id for c in manifest.clips) == ["user_walk_0", "user_walk_1", "user_walk_2"]
    assert "NaN or infinite" in manifest.failures["user_broken"]
    assert "too short" in manifest.failures["user_short"]
    cache = Cache.load(out)
    assert np.isfinite(cache.normalizer.mean).all() and np.isfinite(cache.normalizer.std).all()


def test_a_folder_of_only_bad_files_says_why_and_writes_nothing(tmp_path, capsys):
    from core.tools.data import main

    folder = tmp_path / "in"
    folder.mkdir()
    (folder / "bad.bvh").write_text("HIERARCHY\nROOT Hips\n{\n")
    assert main(["build", "--folder", str(folder), "--out", str(tmp_path / "cache")]) == 1
    err = capsys.readouterr().err
    assert "no usable clip" in err and "user_bad" in err and "Traceback" not in err
    assert not (tmp_path / "cache" / "manifest.json").exists()


def test_identical_clips_share_one_split(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    write_walk(folder / "walk.bvh", seed=3)
    for i in range(40):
        (folder / f"copy_{i:02d}.bvh").write_bytes((folder / "walk.bvh").read_bytes())
    manifest = _build_folder(folder, tmp_path / "cache")
    assert len(manifest.clips) == 41
    assert {c.split for c in manifest.clips} == {"train"}  # copies never reach the held-out sets


def test_a_lying_frame_time_is_warned_about_and_can_be_overridden(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    path = write_walk(folder / "fast.bvh", frames=600, fps=60.0)
    text = path.read_text()
    header = next(line for line in text.splitlines() if line.startswith("Frame Time"))
    path.write_text(text.replace(header, "Frame Time: 0.00138889"))  # says 720 fps: 12x too fast
    manifest = _build_folder(folder, tmp_path / "lying")
    assert "moves faster than a person" in manifest.warnings["user_fast"]
    fixed = _build_folder(folder, tmp_path / "flag", frame_time=1 / 60)
    assert not fixed.warnings and fixed.clips[0].frames == 299  # 10 s at 30 fps
    (folder / "fast.json").write_text('{"frame_time": 0.0166667}')
    sidecar = _build_folder(folder, tmp_path / "sidecar")
    assert not sidecar.warnings and sidecar.clips[0].frames == 299


def test_a_header_slower_than_the_data_is_fixed_from_the_command_line(tmp_path, capsys):
    """CMU 18_01-style: 120 fps data whose header says 30 fps is read 4x slow unless told."""
    from core.tools.data import main

    folder = tmp_path / "in"
    folder.mkdir()
    path = write_walk(folder / "slow.bvh", frames=480, fps=120.0)  # 4 s
    text = path.read_text()
    header = next(line for line in text.splitlines() if line.startswith("Frame Time"))
    path.write_text(text.replace(header, "Frame Time: 0.0333333"))
    assert main(["build", "--folder", str(folder), "--out", str(tmp_path / "as_read")]) == 0
    as_read = json.loads((tmp_path / "as_read" / "manifest.json").read_text())
    assert as_read["clips"][0]["frames"] == pytest.approx(479, abs=1)  # 16 s: four times too long
    args = ["build", "--folder", str(folder), "--out", str(tmp_path / "fixed"), "--frame-time", "0.0083333"]
    assert main(args) == 0
    fixed = json.loads((tmp_path / "fixed" / "manifest.json").read_text())
    assert fixed["clips"][0]["frames"] == pytest.approx(119, abs=1)  # 4 s at 30 fps
    assert main([*args[:-1], "2"]) == 2 and "--frame-time is seconds a frame" in capsys.readouterr().err


def test_a_walk_over_pair_ends_in_front_of_the_other_person():
    """The walker of a walk-over pair is placed per crop: whatever it walks, it ends about a metre
    in front of person a (who faces +z in its canonical frame) and walks toward that point."""
    from core.data.cache import WALK_OVER, SyntheticPair

    pair = SyntheticPair(a="a", b="b", split="train", arrangement=WALK_OVER, offset=[0.1, 1.0], heading=0.6)
    root = np.stack([0.2 * np.sin(np.linspace(0, 3, 90)), np.full(90, 0.9), np.linspace(0, 3.0, 90)], -1)
    positions = np.repeat(root[:, None], 22, axis=1)
    positions[:, 1:, 1] -= 0.5
    feats = motion.features_from_positions(positions)
    placed = motion.positions_from_features(pair.place(feats))
    np.testing.assert_allclose(placed[-1, 0, [0, 2]], [0.1, 1.0], atol=1e-6)
    start, end = placed[0, 0, [0, 2]], placed[-1, 0, [0, 2]]
    assert np.linalg.norm(start - end) > 2.5 and start[1] > end[1]  # comes from in front of a
    bearing = np.arctan2(*(start - end))
    assert abs(bearing - 0.6) < 0.1


def test_walk_over_pairs_leave_the_other_synthetic_pairs_as_they_were(monkeypatch):
    entries = [
        ClipEntry(id=f"c{i}", source="bandai-namco", file="f", start=0, frames=100, texts=[f"a person {v}"],
                  licence="l", content=c, split="train")
        for i, (c, v) in enumerate([("walk", "walks"), ("bow", "bows"), ("wave-left-hand", "waves")] * 4)
    ]  # fmt: skip
    with_them = build._synthetic_pairs(entries, 30, seed=3)
    plain = [p for p in with_them if p.arrangement != "walk_over"]
    walk_over = [p for p in with_them if p.arrangement == "walk_over"]
    assert len(plain) == 30 and walk_over
    assert all(p.texts_b and "walks over" in p.texts_b[0] for p in walk_over)
    assert all(e.content == "walk" for p in walk_over for e in entries if e.id == p.b)
    monkeypatch.setattr(build, "_walk_over_pairs", lambda *args: [])
    without = build._synthetic_pairs(entries, 30, seed=3)
    assert [p.to_json() for p in plain] == [p.to_json() for p in without]


def test_walk_over_samples_sometimes_carry_only_the_walkers_own_caption(user_cache):
    """Users often type no interaction prompt: a quarter of the walk-over samples train without
    one, the walker's own caption ("walks over to them") saying what happens."""
    from core.data.cache import WALK_OVER, SyntheticPair

    out, _, _ = user_cache
    cache = Cache.load(out)
    walks = [c for c in cache.manifest.clips if not c.is_pair][:2]
    for c in walks:
        c.split = "train"
    cache.manifest.synthetic_pairs = [
        SyntheticPair(a=walks[0].id, b=walks[1].id, split="train", arrangement=WALK_OVER, offset=[0.0, 1.0],
                      heading=0.3, interaction_texts=["one person walks over to the other"],
                      texts_b=["a person walks over to them"])
    ]  # fmt: skip
    data = dataset.PairMotionDataset(cache, "train", max_frames=40, seed=1, real_fraction=0.0)
    samples = [data[i] for i in range(200)]
    walker = [s for s in samples if s["text"] == "a person walks over to them"]
    alone = sum(s["interaction"] == "" for s in walker) / len(walker)
    assert 0.1 < alone < 0.4
    assert {s["interaction"] for s in samples} == {"", "one person walks over to the other"}
