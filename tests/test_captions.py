"""Captions: Bandai-Namco labels -> phrasings, CMU descriptions -> sentences, pair texts, mirroring."""

from __future__ import annotations

import json
import re

import pytest

from core.data import captions as cap
from core.text_mirror import mirror_text

BANDAI = ("dataset-1", "dataset-2")


def _label_words(dataset_dir, name):
    return [w.split("_", 1)[1] for w in (dataset_dir / "cfg" / name).read_text().split()]


# ---------------------------------------------------------------- Bandai-Namco


@pytest.mark.parametrize("style", sorted(cap.STYLES))
@pytest.mark.parametrize("content", sorted(cap.CONTENTS))
def test_every_label_pair_has_many_distinct_deterministic_captions(content, style):
    texts = cap.bandai_captions(content, style)
    assert len(texts) >= 8
    assert len(set(texts)) == len(texts)
    assert texts == cap.bandai_captions(content, style)
    for t in texts:
        assert t == t.strip() and "  " not in t and "|" not in t and "{" not in t
        assert re.match(r"^(a|an|the|someone|somebody) ", t), t


def test_examples_of_the_brief_are_produced():
    assert "an elderly person waves with the left hand" in cap.bandai_captions("wave-left-hand", "elderly")
    assert "someone walks slowly and tiredly" in cap.bandai_captions("walk", "tired")
    assert "a happy person bows" in cap.bandai_captions("bow", "happy")
    assert "a youthful person raises both hands" in cap.bandai_captions("raise-up-both-hands", "youthful")
    assert any(
        t.endswith("walks backwards in a proud manner") for t in cap.bandai_captions("walk-back", "proud")
    )
    assert any(t.endswith("kicks angrily") for t in cap.bandai_captions("kick", "angry"))


def test_first_caption_names_content_and_style():
    assert cap.bandai_captions("bow", "happy")[0] == "a happy person bows"
    assert cap.bandai_captions("walk", "normal")[0] == "a person walks"
    assert (
        cap.bandai_captions("wave-right-hand", "exhausted")[0] == "a tired person waves with the right hand"
    )


def test_sides_follow_the_labels():
    """The data's left is the performer's own left (checked by FK on the BVH files): keep it."""
    for style in ("normal", "happy", "elderly"):
        for content, side, other in (
            ("wave-left-hand", "left", "right"),
            ("raise-up-right-hand", "right", "left"),
            ("walk-turn-left", "left", "right"),
            ("bye", "right", "left"),
        ):
            texts = cap.bandai_captions(content, style)
            assert any(re.search(rf"\b{side}\b", t) for t in texts)
            assert not any(re.search(rf"\b{other}\b", t) for t in texts)
    assert not any("left" in t or "right" in t for t in cap.bandai_captions("wave-both-hands", "normal"))


@pytest.mark.parametrize("style", ["normal", "angry", "feminine", "masculinity", "chimpira"])
@pytest.mark.parametrize("side_content", ["wave-{}-hand", "raise-up-{}-hand", "walk-turn-{}", "walk-{}"])
def test_mirrored_captions_are_the_other_sides_captions(side_content, style):
    left = cap.bandai_captions(side_content.format("left"), style)
    right = cap.bandai_captions(side_content.format("right"), style)
    assert [mirror_text(t) for t in left] == right


def test_gendered_subjects_never_contradict_the_style():
    for content in cap.CONTENTS:
        assert not any(
            re.search(r"\bman\b|\bmen\b|\bhis\b", t) for t in cap.bandai_captions(content, "feminine")
        )
        for style in ("masculine", "masculinity"):
            assert not any(re.search(r"\bwoman\b|\bher\b", t) for t in cap.bandai_captions(content, style))
    assert "a masculine man" not in " ".join(cap.bandai_captions("walk", "masculine"))
    assert any("his left hand" in t for t in cap.bandai_captions("wave-left-hand", "masculine"))


def test_unknown_label_raises():
    with pytest.raises(KeyError):
        cap.bandai_captions("moonwalk", "normal")


def test_real_labels_are_zero_based_and_all_have_words(shared_data):
    """Every clip's json indexes the cfg files 0-based (it agrees with the file name)."""
    root = shared_data / "bandai-namco"
    n = 0
    for dataset in BANDAI:
        d = root / dataset
        assert set(_label_words(d, "content_label.txt")) <= set(cap.CONTENTS)
        assert set(_label_words(d, "style_label.txt")) <= set(cap.STYLES)
        contents, styles = _label_words(d, "content_label.txt"), _label_words(d, "style_label.txt")
        for bvh in sorted((d / "data").glob("*.bvh.gz")):
            label = json.loads(bvh.with_name(bvh.name.replace(".bvh.gz", ".json")).read_text())
            content, style = contents[label["content"]], styles[label["style"]]
            assert bvh.name.startswith(f"{dataset}_{content}_{style}_")
            n += 1
    assert n > 2900


# ---------------------------------------------------------------- CMU

CSV = (
    '"Subject","Trial #","Motion Description","framerate","Frames 60fps","Status","Worked on by"\n'
    '1,1,"playground - forward jumps, turn around",120,1376,"Centered","x"\n'
    '2,3,"run/jog",120,1,"",""\n'
    '7,4,"slow walk",120,1,"",""\n'
    '9,9,"",120,1,"",""\n'
    '6,14,"basketball - crossover dribble, shoot",120,1,"",""\n'
    '5,3,"dance - sideways arabesque, turn step, folding arms",120,1,"",""\n'
    '1,8,"playground - climb, sit, dangle legs, rock back, lower self to ground",120,1,"",""\n'
    '144,21,"Punch_Sequence001",120,1,"",""\n'
)


@pytest.fixture
def cmu_table(tmp_path):
    path = tmp_path / "cmu.csv"
    path.write_text(CSV)
    return cap.load_cmu_descriptions(path)


def test_load_cmu_descriptions(cmu_table):
    assert len(cmu_table) == 8
    assert cmu_table[(1, 1)] == "playground - forward jumps, turn around"
    assert cmu_table[(9, 9)] == ""


def test_cmu_captions_are_sentences_plus_the_raw_description(cmu_table):
    texts = cap.cmu_captions(1, 1, cmu_table)
    assert texts[0] == "a person does forward jumps on a playground and turns around"
    assert "someone does forward jumps on a playground and turns around" in texts
    assert "playground - forward jumps, turn around" in texts
    assert cap.cmu_captions(2, 3, cmu_table)[0] == "a person runs or jogs"
    assert cap.cmu_captions(7, 4, cmu_table)[0] == "a person walks slowly"
    assert (
        cap.cmu_captions(6, 14, cmu_table)[0]
        == "a person plays basketball, does a crossover dribble and shoots"
    )
    assert cap.cmu_captions(5, 3, cmu_table)[0] == (
        "a person dances with a sideways arabesque, a turn step and folding arms"
    )
    assert cap.cmu_captions(1, 8, cmu_table)[0] == (
        "a person climbs on a playground, sits, dangles their legs, rocks back "
        "and lowers themselves to the ground"
    )
    assert "punch sequence" in cap.cmu_captions(144, 21, cmu_table)


def test_cmu_captions_empty_and_missing(cmu_table):
    assert cap.cmu_captions(9, 9, cmu_table) == []
    with pytest.raises(KeyError):
        cap.cmu_captions(99, 1, cmu_table)


def test_every_real_cmu_clip_gets_captions(shared_data):
    table = cap.load_cmu_descriptions(shared_data / "cmu" / "cmu-descriptions.csv")
    assert len(table) > 2000
    clips = sorted((shared_data / "cmu" / "subjects").glob("*/*.bvh.gz"))
    assert clips
    for bvh in clips:
        subject, trial = (int(x) for x in re.match(r"(\d+)_(\d+)", bvh.name).groups())
        texts = cap.cmu_captions(subject, trial, table)
        assert len(texts) >= 2 and texts[0].startswith("a person "), (bvh.name, texts)


# ---------------------------------------------------------------- two people


def test_salsa_texts():
    lead, follow, pair = (
        cap.salsa_person_captions("lead"),
        cap.salsa_person_captions("follow"),
        cap.salsa_interaction_captions(),
    )
    assert len(lead) == len(follow) == len(pair) >= 5
    assert all("lead" in t for t in lead) and all("follow" in t or "leads" in t for t in follow)
    assert "two people dance salsa together" in pair
    with pytest.raises(ValueError):
        cap.salsa_person_captions("partner")


def test_synthetic_pair_texts():
    texts = cap.synthetic_interaction_captions("a person waves", "an elderly person bows", "facing")
    assert texts[0] == "two people face each other; one waves while the other bows"
    same = cap.synthetic_interaction_captions("a tired person walks", "someone walks", "side_by_side")
    assert same[0] == "two people walk side by side"
    assert not any("while the other walks" in t for t in same)
    dash = cap.synthetic_interaction_captions("a man dashes forward", "a child dashes forward", "approaching")
    assert dash[0] == "two people dash forward toward each other"
    for arrangement in cap.ARRANGEMENTS:
        got = cap.synthetic_interaction_captions(
            cap.bandai_captions("wave-left-hand", "happy")[0],
            cap.bandai_captions("bow", "sad")[0],
            arrangement,
        )
        assert len(got) >= 2 and all("waves with the left hand" in t and "bows" in t for t in got)
    odd = cap.synthetic_interaction_captions("jumping jacks", "a person bows", "apart")
    assert all("jumping jacks" in t and "a person bows" in t for t in odd)
    with pytest.raises(KeyError):
        cap.synthetic_interaction_captions("a person waves", "a person bows", "on_top")


def test_plural_verb_phrase():
    assert cap.plural_verb_phrase("dashes forward") == "dash forward"
    assert cap.plural_verb_phrase("raises both hands") == "raise both hands"
    assert cap.plural_verb_phrase("is walking") == "are walking"
    assert cap.plural_verb_phrase("carries a box") == "carry a box"


# ---------------------------------------------------------------- mirroring


@pytest.mark.parametrize(
    ("text", "mirrored"),
    [
        ("turns left", "turns right"),
        ("Left hand up, then RIGHT", "Right hand up, then LEFT"),
        ("spins clockwise", "spins counterclockwise"),
        ("spins counterclockwise", "spins clockwise"),
        ("Counterclockwise, then anticlockwise", "Clockwise, then clockwise"),
        ("a counter-clockwise and an anti-clockwise turn", "a clockwise and a clockwise turn"),
        ("CLOCKWISE", "COUNTERCLOCKWISE"),
        ("waves the left-hand; lefthand, Lefthanded, leftward, rightmost", None),
        ("leftover rights, bright, copyright, lefty", "leftover rights, bright, copyright, lefty"),
        ("he stops right away and turns right", "he stops right away and turns left"),
        ("An anticlockwise turn, a clockwise one", "A clockwise turn, a counterclockwise one"),
        ("all right, do it right now, then go right", "all right, do it right now, then go left"),
    ],
)
def test_mirror_text(text, mirrored):
    if mirrored is None:
        mirrored = "waves the right-hand; righthand, Righthanded, rightward, leftmost"
    assert mirror_text(text) == mirrored


def test_mirror_never_makes_countercounterclockwise():
    for t in ("counterclockwise", "clockwise", "anticlockwise", "turns counterclockwise then clockwise"):
        once, twice = mirror_text(t), mirror_text(mirror_text(t))
        assert "countercounter" not in once and "countercounter" not in twice
    assert mirror_text(mirror_text("turns counterclockwise then clockwise")) == (
        "turns counterclockwise then clockwise"
    )


def test_mirror_is_an_involution_on_our_captions():
    for content in cap.CONTENTS:
        for t in cap.bandai_captions(content, "happy"):
            assert mirror_text(mirror_text(t)) == t
