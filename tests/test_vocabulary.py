"""The vocabulary: what a checkpoint says it knows, and prompts flagged before any sampling."""

from __future__ import annotations

import json

import pytest

from core import vocabulary as vocab
from core.vocabulary import KnownAction, Vocabulary, motion_words


def _action(name, seconds=60.0, clips=10, captions=None, kind=vocab.PERSON):
    return KnownAction(
        name, [f"a person {name}"], captions or [name], clips=clips, seconds=seconds, kind=kind
    )


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("a tired man walks", "walks"),
        ("A sprinter races ahead.", "races ahead"),
        ("someone does swordplay", "does swordplay"),
        ("she bows", "bows"),
        ("two people dance salsa together", "dance salsa together"),
        ("jump forward", "jump forward"),
    ],
)
def test_motion_words_leave_out_the_subject(text, words):
    assert motion_words(text) == words


def test_json_round_trip_and_merge_adds_counts():
    a = Vocabulary([_action("walks"), _action("bows", seconds=10, clips=2)], threshold=0.05)
    again = Vocabulary.from_json(json.loads(json.dumps(a.to_json())))
    assert again.to_json() == a.to_json()
    assert again.actions[1].rare and not again.actions[0].rare
    merged = a.merged(Vocabulary([_action("walks", seconds=30, clips=3), _action("dribbles")]))
    names = [x.name for x in merged.actions]
    assert names == ["walks", "bows", "dribbles"]
    assert merged.actions[0].clips == 13 and merged.actions[0].seconds == 90.0
    assert merged.threshold == 0.05
    assert [x.name for x in merged.search("dribb")] == ["dribbles"]


def test_a_checkpoint_without_a_vocabulary_warns_of_nothing():
    empty = Vocabulary.from_json(None)
    assert len(empty) == 0 and empty.warnings("a man sits down", encoder=None) == []
    with pytest.raises(ValueError):
        Vocabulary.from_json({"actions": [{"nonsense": 1}]})


def test_the_default_lists_its_actions_one_a_line():
    from core.generate import known_actions

    v = known_actions()
    names = [a.name for a in v.actions]
    assert {"walks", "runs", "bows", "waves with the right hand", "walks backwards"} <= set(names)
    assert len(v.of_kind(vocab.PAIR)) >= 1 and len(v.of_kind(vocab.PERSON)) >= 15
    lines = [a.line() for a in v.actions]
    assert all("\n" not in line and "clip" in line for line in lines)
    kick = next(a for a in v.actions if a.name == "kicks")
    assert kick.rare and "rare" in kick.line()


@pytest.mark.slow
def test_calibrated_threshold_meets_both_goals_on_the_default():
    """At least 90 % of everyday actions the default never saw are flagged, at most 10 % of
    paraphrases of what it knows, on the calibration lists and on the held-out ones."""
    from core.generate import known_actions
    from core.text import get_encoder
    from core.tools.vocabulary import rates

    r = rates(known_actions(), get_encoder())
    for part in ("calibration", "held_out"):
        assert r[part]["unknown_flagged"] >= 0.9, r
        assert r[part]["known_flagged"] <= 0.1, r
        assert r[part]["unknown_prompts"] >= 20 and r[part]["known_prompts"] >= 20


def test_the_prompt_lists_hold_no_training_caption():
    from core.data.captions import CONTENTS, _phrase
    from core.eval import vocabulary_prompts as prompts

    lists = [prompts.CALIBRATION_UNKNOWN, prompts.CALIBRATION_KNOWN, prompts.HELD_OUT_UNKNOWN]
    lists.append(prompts.HELD_OUT_KNOWN)
    assert len(prompts.CALIBRATION_UNKNOWN) >= 40 and len(prompts.CALIBRATION_KNOWN) >= 40
    labels = {_phrase(vp).lower() for vps in CONTENTS.values() for vp in vps}
    for texts in lists:
        assert len(set(texts)) == len(texts)
        for t in texts:
            assert motion_words(t).lower() not in labels, t


@pytest.mark.slow
def test_prompts_are_flagged_before_sampling_and_on_the_result():
    from core.generate import check_prompts, generate_scene
    from core.scene import PersonSpec, SamplerSettings, SceneRequest

    request = SceneRequest(
        [PersonSpec("a man sits down on a chair", 30), PersonSpec("a person walks forward", 30)],
        "two people hug",
        SamplerSettings(steps=2),
    )
    early = check_prompts(request)
    assert any(w.startswith("Character 1: 'a man sits down on a chair' is not among") for w in early)
    assert any("nearest known:" in w for w in early)
    assert not any(w.startswith("Character 2:") for w in early)
    assert any(w.startswith("The interaction text: 'two people hug'") for w in early)
    people = generate_scene(request)
    assert any("a man sits down on a chair" in w for w in people[0].warnings)
    assert not any(w.startswith("Character 2") for w in people[1].warnings)


def test_cli_lists_actions(capsys):
    from freemotion_blender import cli

    assert cli.main(["--list-actions"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("walks:") and len(out) >= 20


def test_cli_list_actions_refuses_a_missing_checkpoint(capsys, tmp_path):
    from freemotion_blender import cli

    assert cli.main(["--list-actions", "--checkpoint", str(tmp_path / "none.safetensors")]) == 1
    assert "freemotion: error:" in capsys.readouterr().err
