"""The InterHuman reader on a miniature dataset written in the real layout (both variants)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from core.data import interhuman as ih

COLUMNS = 320  # 62 joints x 3 positions + 21 x 6 rotations = 312, plus a few extra columns

# Rough z-up heights of the 22 SMPL joints of a standing person (pelvis 0.9 m, head 1.6 m, toes 0.03 m).
_HEIGHTS = np.array(
    [0.9, 0.82, 0.82, 1.0, 0.48, 0.48, 1.13, 0.08, 0.08, 1.2, 0.03, 0.03]
    + [1.42, 1.35, 1.35, 1.6, 1.38, 1.38, 1.1, 1.1, 0.85, 0.85]
)


def _person(rng: np.random.Generator, frames: int) -> np.ndarray:
    """A plausible processed InterHuman person: z-up metres, walking along +y, random 6D values."""
    data = rng.normal(99.0, 1.0, (frames, COLUMNS)).astype(np.float32)  # columns we must not read
    t = np.arange(frames)[:, None]
    pos = np.zeros((frames, 22, 3), np.float32)
    pos[..., 0] = rng.uniform(-0.25, 0.25, 22)  # x: across the body
    pos[..., 1] = 0.02 * t + rng.uniform(-0.1, 0.1, 22)  # y: forward (horizontal in z-up)
    pos[..., 2] = _HEIGHTS + rng.normal(0, 0.01, (frames, 22))  # z: height
    data[:, :66] = pos.reshape(frames, 66)
    data[:, 186:312] = rng.uniform(-1, 1, (frames, 126))
    return data


# clip id -> frames; which split; texts
CLIPS = {
    "1001": 40,
    "1002": 15,  # exactly the minimum: kept
    "1003": 14,  # too short: dropped
    "1004": 30,  # listed in train but also in the ignore list
    "1005": 25,  # last line of train.txt, no trailing newline (the official loaders drop it)
    "2001": 20,  # val
    "3001": 20,  # not listed anywhere
}
TRAIN = ["1001", "1002", "1003", "1004", "1005"]


def _annots(clip_id: str) -> list[str]:
    return [f"two people greet each other ({clip_id}, {k})" for k in range(3)]


def _write_dataset(root: Path, layout: str, nested: bool = False, separate: bool = True) -> dict:
    rng = np.random.default_rng(0)
    arrays = {}
    sub = Path("group_a") if nested else Path()
    for clip_id, frames in CLIPS.items():
        for person in ("person1", "person2"):
            arrays[clip_id, person] = _person(rng, frames)
            path = root / "motions_processed" / sub / person / f"{clip_id}.npy"
            path.parent.mkdir(parents=True, exist_ok=True)
            np.save(path, arrays[clip_id, person])
        annots = root / "annots" / sub / f"{clip_id}.txt"
        annots.parent.mkdir(parents=True, exist_ok=True)
        annots.write_text("\n".join(_annots(clip_id)) + "\n")
        if separate and clip_id != "1002":  # one clip without per-person texts
            for k, who in ((1, "text1"), (2, "text2")):
                path = root / "separate_annots" / sub / who / f"{clip_id}.txt"
                path.parent.mkdir(parents=True, exist_ok=True)
                lines = [f"person {k} of {clip_id} waves, line {i}" for i in range(3)]
                path.write_text("\n".join(lines) + "\n")
    lists = root / "split" if layout == "freemotion" else root
    lists.mkdir(parents=True, exist_ok=True)
    (lists / "train.txt").write_text("\n".join(TRAIN))  # no newline after the last id
    (lists / "val.txt").write_text("2001\n")
    (lists / "test.txt").write_text("")
    (lists / "ignore_list.txt").write_text("1004\n")
    return arrays


@pytest.fixture(params=["freemotion", "intergen"])
def dataset(request, tmp_path):
    root = tmp_path / request.param
    arrays = _write_dataset(root, request.param, separate=request.param == "freemotion")
    return root, request.param, arrays


def test_keeps_exactly_the_right_clips(dataset):
    root, layout, _ = dataset
    index = ih.InterHumanIndex(root, "train")
    assert index.layout == layout
    assert index.ids == ["1001", "1002", "1005"]
    assert "1005" in index and "1004" not in index
    assert index.skipped == {"1003": "14 frames < 15", "1004": "in ignore list"}
    assert ih.InterHumanIndex(root, "val").ids == ["2001"]
    assert len(ih.InterHumanIndex(root, "test")) == 0


def test_missing_split_list_is_an_error(dataset):
    root, _, _ = dataset
    with pytest.raises(FileNotFoundError, match="holdout.txt"):
        ih.InterHumanIndex(root, "holdout")


def test_load_person_converts_z_up_to_y_up(dataset):
    root, _, arrays = dataset
    raw = arrays["1001", "person1"]
    positions, rotations = ih.load_person(root / "motions_processed" / "person1" / "1001.npy")
    assert positions.shape == (40, 22, 3) and rotations.shape == (40, 21, 6)
    assert positions.dtype == np.float32 and rotations.dtype == np.float32
    zup = raw[:, :66].reshape(40, 22, 3)
    np.testing.assert_allclose(positions[..., 0], zup[..., 0])  # x' = x
    np.testing.assert_allclose(positions[..., 1], zup[..., 2])  # y' = z
    np.testing.assert_allclose(positions[..., 2], -zup[..., 1])  # z' = -y
    np.testing.assert_array_equal(rotations.reshape(40, 126), raw[:, 186:312])
    # y is up: the head is high and the toes are low; the walk along +y (z-up) goes along -z now
    assert positions[:, 15, 1].min() > 1.5 and positions[:, [10, 11], 1].max() < 0.1
    assert positions[-1, 0, 2] < positions[0, 0, 2] - 0.5
    assert np.abs(positions).max() < 3.0  # none of the filler columns (~99) leaked in


def test_load_person_rejects_narrow_files(tmp_path):
    path = tmp_path / "x.npy"
    np.save(path, np.zeros((20, 192), np.float32))  # already-reduced [T, 192]: not a processed file
    with pytest.raises(ValueError, match="312"):
        ih.load_person(path)


def test_items_carry_motions_and_aligned_texts(dataset):
    root, layout, arrays = dataset
    index = ih.InterHumanIndex(root, "train")
    clip = index["1005"]
    assert clip.id == "1005"
    assert clip.person1.positions.shape == (25, 22, 3) and clip.person2.rotations.shape == (25, 21, 6)
    np.testing.assert_allclose(clip.person2.positions[..., 1], arrays["1005", "person2"][:, 2:66:3])
    assert clip.texts == _annots("1005")
    if layout == "freemotion":
        assert clip.text1 == [f"person 1 of 1005 waves, line {i}" for i in range(3)]
        assert clip.text2 == [f"person 2 of 1005 waves, line {i}" for i in range(3)]
        for i in range(3):  # line i of each file belongs together
            assert clip.texts[i].endswith(f"{i})") and clip.text1[i].endswith(str(i))
        assert index["1002"].text1 is None and index["1002"].text2 is None
    else:
        assert clip.text1 is None and clip.text2 is None
    assert [c.id for c in index] == index.ids
    assert index[0].id == "1001"


def test_nested_folders_and_misaligned_texts(tmp_path):
    root = tmp_path / "nested"
    _write_dataset(root, "freemotion", nested=True)
    short = root / "separate_annots" / "group_a" / "text2" / "1001.txt"
    short.write_text("only one line\n")
    # a blank inner line and trailing blank lines
    (root / "annots" / "group_a" / "1005.txt").write_text("first\n\nthird\n\n\n")
    index = ih.InterHumanIndex(root, "train")
    assert index.ids == ["1001", "1002", "1005"]
    assert index.clips[0].annots == root / "annots" / "group_a" / "1001.txt"
    assert index["1001"].text1 is None  # text2 has 1 line for 3 interaction lines: not aligned
    clip = index["1005"]
    assert clip.texts == ["first", "third"]  # the blank line is dropped together with its per-person lines
    assert clip.text1 == ["person 1 of 1005 waves, line 0", "person 1 of 1005 waves, line 2"]


def test_read_id_list_strips_lines(tmp_path):
    path = tmp_path / "ids.txt"
    path.write_bytes(b"a1\r\n b2 \n\nc3")
    assert ih.read_id_list(path) == {"a1", "b2", "c3"}


def test_the_builder_reads_an_interhuman_root_as_a_source(dataset, tmp_path):
    """``python -m core.tools.data build --interhuman``: every kept pair, in the split its lists
    give it, with its texts, and the two people as far apart as in the files."""
    from core import motion
    from core.data.cache import Cache
    from core.tools.data import main

    root, layout, arrays = dataset
    out = tmp_path / "cache"
    assert main(["build", "--interhuman", str(root), "--out", str(out), "--workers", "1"]) == 0
    cache = Cache.load(out)
    clips = {c.id: c for c in cache.manifest.clips}
    assert sorted(clips) == ["interhuman_1001", "interhuman_1002", "interhuman_1005", "interhuman_2001"]
    assert {k: c.split for k, c in clips.items()} == {
        "interhuman_1001": "train",
        "interhuman_1002": "train",
        "interhuman_1005": "train",
        "interhuman_2001": "val",
    }
    c = clips["interhuman_1005"]
    assert c.is_pair and c.frames == 24 and c.interaction_texts == _annots("1005")
    own = layout == "freemotion"
    assert c.texts == ([f"person 1 of 1005 waves, line {i}" for i in range(3)] if own else _annots("1005"))
    a, b = (motion.positions_from_features(cache.clip(c, partner)) for partner in (False, True))
    apart = np.linalg.norm(a[:, 0, [0, 2]] - b[:, 0, [0, 2]], axis=-1)
    z_up = arrays["1005", "person1"][:24, :2] - arrays["1005", "person2"][:24, :2]
    np.testing.assert_allclose(apart, np.linalg.norm(z_up, axis=-1), atol=1e-4)
