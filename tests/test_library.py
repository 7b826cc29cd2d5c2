"""A studio's motion library read as teaching material: captions from names, bad files refused
with the reason, and nothing written into the folder."""

from __future__ import annotations

import json

import numpy as np
import pytest
from library_fixtures import body, make_library, write_take

from core import library
from core.scene import InvalidInput


@pytest.mark.parametrize(
    ("name", "words"),
    [
        ("Jump_Forward_03.bvh", ["jump", "forward"]),
        ("karate_07.bvh.gz", ["karate"]),
        ("sitDownSlowly.bvh", ["sit", "down", "slowly"]),
        ("HTTPWalk_take2.fbx", ["http", "walk"]),
    ],
)
def test_words_of_a_file_name(name, words):
    assert library.words_of(name) == words


def test_phrasings_conjugate_a_verb_and_do_a_noun():
    assert library.phrasings(["jump", "forward"])[:2] == ["a person jumps forward", "someone jumps forward"]
    assert "someone does a forward jump" in library.phrasings(["jump", "forward"])
    assert "a person is dancing" in library.phrasings(["dance"])
    assert library.phrasings(["karate"])[:2] == ["a person does karate", "someone practises karate"]


def _listing(root):
    return sorted((str(p.relative_to(root)), p.stat().st_size) for p in root.rglob("*"))


def test_a_library_is_read_by_action_and_left_as_it_was(tmp_path):
    root = make_library(tmp_path / "lib")
    write_take(root / "Dribble" / "Dribble_Backward_01.bvh", body("walk", 60))
    before = _listing(root)
    lib = library.read_library(root)
    assert _listing(root) == before
    actions = lib.actions()
    assert set(actions) == {"arms up", "sway", "dribble"}
    assert len(actions["arms up"]) == 2
    assert actions["dribble"][0].texts[0] == "a person dribbles backward"
    assert actions["sway"][0].texts[0] == "a person sways"
    clip = actions["arms up"][0]
    assert clip.positions.shape[1:] == (22, 3) and abs(len(clip.positions) - 90) <= 1
    assert clip.seconds == pytest.approx(3.0, abs=0.05)
    assert lib.skipped == {} and lib.warnings == {}


def test_sidecar_captions_win_over_names(tmp_path):
    root = make_library(tmp_path / "lib", per_action=1)
    (root / "captions.json").write_text(json.dumps({"Arms_Up_01": ["a person celebrates a goal"]}))
    (root / "Sway" / "captions.csv").write_text("file,caption\nsway_01.bvh,a person rocks on the spot\n")
    lib = library.read_library(root)
    texts = {c.action: c.texts for c in lib.clips}
    assert texts["arms up"] == ["a person celebrates a goal"]
    assert texts["sway"] == ["a person rocks on the spot"]


def test_bad_files_are_skipped_with_the_reason(tmp_path):
    root = make_library(tmp_path / "lib", per_action=1)
    (root / "Broken").mkdir()
    (root / "Broken" / "empty.bvh").write_text("")
    (root / "Broken" / "garbage.bvh").write_text("HIERARCHY\nROOT x {\n")
    write_take(root / "Short" / "short_01.bvh", body("sway", 12))
    # A skeleton no preset knows: the project's own file with its joints renamed.
    text = (root / "Sway" / "sway_01.bvh").read_text()
    for k, name in enumerate(("pelvis", "left_hip", "right_hip", "spine1")):
        text = text.replace(f" {name}\n", f" Bone{k:03d}\n")
    (root / "Odd").mkdir()
    (root / "Odd" / "odd_01.bvh").write_text(text)
    lib = library.read_library(root)
    assert {c.action for c in lib.clips} == {"arms up", "sway"}
    assert "cannot be read" in lib.skipped["Broken/empty.bvh"]
    assert "cannot be read" in lib.skipped["Broken/garbage.bvh"]
    assert "too short" in lib.skipped["Short/short_01.bvh"]
    assert "joint_map.json" in lib.skipped["Odd/odd_01.bvh"]
    assert len(lib.messages()) == 4


def test_a_frame_time_that_disagrees_with_the_motion_is_warned(tmp_path):
    root = tmp_path / "lib"
    path = write_take(root / "Walk" / "walk_01.bvh", body("walk", 900))
    path.write_text(path.read_text().replace("Frame Time: 0.03333333", "Frame Time: 0.00166667"))
    lib = library.read_library(root)
    assert "faster than a person" in lib.warnings["Walk/walk_01.bvh"]


def test_folders_with_nothing_usable_are_refused(tmp_path):
    with pytest.raises(InvalidInput, match="does not exist"):
        library.read_library(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InvalidInput, match="holds no .bvh"):
        library.read_library(tmp_path / "empty")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "x.bvh").write_text("not a bvh")
    with pytest.raises(InvalidInput, match="nothing in .* could be used"):
        library.read_library(tmp_path / "bad")
    (tmp_path / "fbx").mkdir()
    (tmp_path / "fbx" / "a.fbx").write_bytes(b"Kaydara FBX Binary")
    with pytest.raises(InvalidInput, match="FBX file is read only inside Blender"):
        library.read_library(tmp_path / "fbx")


def test_two_person_takes_pair_up_by_name(tmp_path):
    root = tmp_path / "lib"
    write_take(root / "Greet" / "A" / "greet_01.bvh", body("arms", 90))
    write_take(root / "Greet" / "B" / "greet_01.bvh", body("walk", 80))
    write_take(root / "Greet" / "B" / "greet_02.bvh", body("walk", 80))
    lib = library.read_library(root)
    (clip,) = lib.clips
    assert clip.partner is not None and len(clip.partner) == len(clip.positions)
    assert abs(len(clip.positions) - 80) <= 1
    assert clip.interaction_texts and "B/greet_02.bvh" in next(iter(lib.skipped))
    lead, follow = library.features(clip)
    assert lead.shape == follow.shape == (len(clip.positions) - 1, 262) and np.isfinite(follow).all()


def test_the_cmu_test_library_is_cut_as_a_studio_keeps_it(shared_data, tmp_path):
    from core.tools import cmu_library

    made = cmu_library.cut(tmp_path / "lib", shared_data / "cmu")
    assert len(made) == 25 and all(p.is_symlink() for p in made)
    names = {p.parent.name for p in made}
    assert names == {"Dribble", "Swordplay", "Ballet"}
