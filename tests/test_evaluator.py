"""The contrastive evaluator (core.eval.network, its training and samples) and the tables of the
paper's metrics (core.eval.paper, core.eval.metrics).

Tiny configurations and synthetic fixtures; tests that need the real dataset cache, the trained
evaluator or a checkpoint are marked slow and skip cleanly without them.
"""

from __future__ import annotations

import types
from pathlib import Path

import numpy as np
import pytest
import torch
from eval_inputs import cache_of

from core import layout, motion
from core.data.cache import Cache
from core.eval import metrics, paper, runner
from core.eval.network import (
    PERSON_DIM,
    Evaluator,
    EvaluatorConfig,
    Evaluators,
    contrastive_loss,
    load_evaluators,
    pad_motions,
    positives,
    save_evaluators,
    strip_contacts,
)
from core.eval.results import Stat, aggregate
from core.eval.samples import SampleSource, select
from core.skeleton import rest_pelvis_height, rest_positions
from core.tools import evaluate

REPO = Path(__file__).resolve().parents[1]
CACHE = REPO / "cache" / "dataset"
EVALUATOR = REPO / "core" / "weights" / "evaluator"


def _tiny(persons: int = 1, **kw) -> Evaluator:
    torch.manual_seed(0)
    return Evaluator(EvaluatorConfig.tiny(persons=persons, **kw)).eval()


def _clip(rng, frames: int, persons: int = 1) -> np.ndarray:
    return rng.normal(size=(frames, persons, layout.FEATURE_DIM)).astype(np.float32)


# --- model shapes and masks -----------------------------------------------------------------------------


@pytest.mark.parametrize("persons", [1, 2])
def test_embeddings_have_the_embedding_size_and_the_latent_scale_as_norm(persons):
    ev = _tiny(persons)
    x = torch.randn(3, 17, persons, layout.FEATURE_DIM)
    mask = torch.ones(3, 17, dtype=torch.bool)
    with torch.no_grad():
        m = ev.encode_motion(x, mask)
        t = ev.encode_text(torch.randn(3, 384))
    assert m.shape == t.shape == (3, ev.config.embed_dim)
    scale = float(ev.latent_scale.detach())
    assert torch.allclose(m.norm(dim=1), torch.full((3,), scale), atol=1e-5)
    assert torch.allclose(t.norm(dim=1), torch.full((3,), scale), atol=1e-5)
    assert scale**2 == pytest.approx(float(ev.logit_scale.detach()), rel=1e-6)
    assert ev.config.input_dim == persons * 258


def test_contacts_are_not_seen():
    ev = _tiny(1)
    x = torch.randn(2, 12, 1, layout.FEATURE_DIM)
    y = x.clone()
    y[..., layout.CONTACTS] = torch.randn(2, 12, 1, 4) * 10
    mask = torch.ones(2, 12, dtype=torch.bool)
    with torch.no_grad():
        assert torch.equal(ev.encode_motion(x, mask), ev.encode_motion(y, mask))
    assert strip_contacts(np.zeros((5, 262))).shape == (5, PERSON_DIM)


def test_wrong_person_count_is_rejected():
    ev = _tiny(2)
    with pytest.raises(ValueError, match="features"):
        ev.encode_motion(torch.randn(1, 10, 1, 262), torch.ones(1, 10, dtype=torch.bool))


@pytest.mark.parametrize("frames_per_token", [1, 3])
def test_padding_changes_nothing(frames_per_token):
    """A clip's embedding is the same alone, padded with garbage under the mask, or in a batch."""
    rng = np.random.default_rng(1)
    ev = _tiny(2, frames_per_token=frames_per_token)
    short, long_ = _clip(rng, 10, 2), _clip(rng, 23, 2)
    x = torch.from_numpy(short)[None]
    mask = torch.ones(1, 10, dtype=torch.bool)
    garbage = torch.cat([x, torch.randn(1, 7, 2, 262) * 50], 1)
    gmask = torch.cat([mask, torch.zeros(1, 7, dtype=torch.bool)], 1)
    with torch.no_grad():
        alone = ev.encode_motion(x, mask)
        padded = ev.encode_motion(garbage, gmask)
    batched = ev.embed_motions([long_, short, long_])
    assert torch.allclose(alone, padded, atol=1e-5)
    assert np.allclose(batched[1], alone[0].double().numpy(), atol=1e-5)
    assert np.allclose(batched[0], batched[2])


def test_the_frames_change_the_embedding():
    rng = np.random.default_rng(2)
    ev = _tiny(1)
    a = _clip(rng, 12)
    b = a.copy()
    b[5, 0, 3] += 5.0
    out = ev.embed_motions([a, b])
    assert not np.allclose(out[0], out[1])


def test_tokens_group_frames_and_mask_partial_tokens():
    ev = _tiny(1, frames_per_token=4)
    x = torch.randn(2, 10, ev.config.input_dim)
    mask = torch.zeros(2, 10, dtype=torch.bool)
    mask[0, :10], mask[1, :5] = True, True
    tokens, valid = ev.motion.tokens(x, mask)
    assert tokens.shape == (2, 3, 4 * ev.config.input_dim)
    assert valid.tolist() == [[True, True, True], [True, True, False]]
    # the second clip's frame 5..9 are zeroed; its token 1 holds frame 4 and zeros
    assert torch.equal(tokens[1, 1, : ev.config.input_dim], x[1, 4])
    assert torch.count_nonzero(tokens[1, 1, ev.config.input_dim :]) == 0


def test_pad_motions():
    rng = np.random.default_rng(3)
    x, mask = pad_motions([_clip(rng, 4)[:, 0], _clip(rng, 6)], persons=1)
    assert x.shape == (2, 6, 1, 262) and mask.sum(1).tolist() == [4, 6]
    assert torch.count_nonzero(x[0, 4:]) == 0
    with pytest.raises(ValueError):
        pad_motions([_clip(rng, 4, 2)], persons=1)


# --- the contrastive objective ----------------------------------------------------------------------------


def test_positives_use_the_valid_captions_both_ways():
    captions = [frozenset({"a", "b"}), frozenset({"b", "c"}), frozenset({"d"}), frozenset({"a"})]
    texts = ["a", "c", "d", "a"]
    pos = positives(captions, texts).numpy()
    expected = np.array(
        [
            [1, 0, 0, 1],  # motion 0 accepts "a" (texts 0 and 3)
            [0, 1, 0, 0],
            [0, 0, 1, 0],
            [1, 0, 0, 1],
        ],
        bool,
    )
    assert (pos == expected).all()
    # "b" is a caption of motions 0 and 1 but was drawn for neither: they stay negatives
    assert not pos[0, 1]


def test_contrastive_loss_matches_its_definition():
    torch.manual_seed(0)
    m, t = torch.randn(4, 8), torch.randn(4, 8)
    pos = torch.eye(4, dtype=torch.bool)
    pos[0, 2] = pos[2, 0] = True
    logits = m @ t.T
    target = pos.float() / pos.float().sum(1, keepdim=True)
    expected = 0.5 * (
        -(target * logits.log_softmax(1)).sum(1).mean() - (target.T * logits.T.log_softmax(1)).sum(1).mean()
    )
    assert float(contrastive_loss(m, t, pos)) == pytest.approx(float(expected), rel=1e-6)
    # with identity targets it is the cross-entropy of CLIP
    ce = 0.5 * (
        torch.nn.functional.cross_entropy(logits, torch.arange(4))
        + torch.nn.functional.cross_entropy(logits.T, torch.arange(4))
    )
    assert float(contrastive_loss(m, t, torch.eye(4, dtype=torch.bool))) == pytest.approx(float(ce), rel=1e-6)


def _synthetic_task(rng, classes: int, per_class: int, frames: int = 16):
    """Class k: noisy frames with an offset on feature 3k; text: a fixed random vector per class
    (the MiniLM side is not needed to learn an alignment)."""
    motions, labels = [], []
    for k in range(classes):
        for _ in range(per_class):
            x = rng.normal(scale=0.3, size=(frames, 1, layout.FEATURE_DIM))
            x[:, 0, 3 * k] += 2.0
            motions.append(x.astype(np.float32))
            labels.append(k)
    return motions, np.array(labels)


def test_a_few_training_steps_raise_retrieval_above_chance():
    rng = np.random.default_rng(0)
    torch.manual_seed(0)
    classes = 16
    text_table = torch.nn.functional.normalize(torch.randn(classes, 384), dim=1)
    train_m, train_y = _synthetic_task(rng, classes, 8)
    test_m, test_y = _synthetic_task(rng, classes, 1)
    ev = Evaluator(EvaluatorConfig.tiny(persons=1, dropout=0.0, frames_per_token=2))

    def r1(model):
        m = model.embed_motions(test_m)
        with torch.no_grad():
            t = model.encode_text(text_table[test_y]).double().numpy()
        return metrics.r_precision(t, m, top_k=1, batch_size=len(test_y))[0]

    before = r1(ev)
    opt = torch.optim.AdamW(ev.parameters(), lr=3e-3)
    ev.train()
    for _ in range(40):
        idx = rng.choice(len(train_y), 16, replace=False)
        x, mask = pad_motions([train_m[i] for i in idx], 1)
        y = train_y[idx]
        pos = torch.from_numpy(y[:, None] == y[None, :])
        loss = contrastive_loss(ev.encode_motion(x, mask), ev.encode_text(text_table[y]), pos)
        opt.zero_grad()
        loss.backward()
        opt.step()
    after = r1(ev)
    chance = 1.0 / len(test_y)  # one held-out clip per class: 1/16
    assert after >= 8 * chance
    assert after > before


# --- save and load ---------------------------------------------------------------------------------------


def test_save_load_round_trip(tmp_path):
    rng = np.random.default_rng(4)
    mean = rng.normal(size=262).astype(np.float32)
    std = rng.uniform(0.5, 2.0, size=262).astype(np.float32)
    torch.manual_seed(0)
    single = Evaluator(EvaluatorConfig.tiny(persons=1), mean, std).eval()
    pair = Evaluator(EvaluatorConfig.tiny(persons=2, embed_dim=8), mean, std).eval()
    with torch.no_grad():
        single.log_logit_scale.fill_(3.0)
    ev = Evaluators(single, pair, metadata={"steps": 7, "note": "x"})
    weights, card = save_evaluators(tmp_path / "ev", ev)
    assert weights.name == "ev.safetensors" and card.name == "ev.json"
    back = load_evaluators(tmp_path / "ev.safetensors")
    assert back.metadata == {"steps": 7, "note": "x"}
    assert back.pair.config.embed_dim == 8 and back.single.config.persons == 1
    clips1 = [_clip(rng, 9), _clip(rng, 14)]
    clips2 = [_clip(rng, 11, 2)]
    assert np.allclose(back.single.embed_motions(clips1), single.embed_motions(clips1))
    assert np.allclose(back.pair.embed_motions(clips2), pair.embed_motions(clips2))
    assert torch.equal(back.single.feature_mean, torch.from_numpy(mean[:258]))
    assert float(back.single.logit_scale.detach()) == pytest.approx(np.exp(3.0), rel=1e-6)
    with pytest.raises(KeyError):
        back["triple"]


def test_load_rejects_other_files(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_evaluators(tmp_path / "missing")
    ev = Evaluators(_tiny(1), _tiny(2))
    _, card = save_evaluators(tmp_path / "ev", ev)
    card.write_text(card.read_text().replace('"freemotion-evaluator"', '"something-else"'))
    with pytest.raises(ValueError, match="not a"):
        load_evaluators(tmp_path / "ev")


# --- samples from a tiny synthetic cache ------------------------------------------------------------------


def _walk(frames: int, start_x: float, speed: float) -> np.ndarray:
    pose = rest_positions()
    pose[:, 1] += rest_pelvis_height()
    out = np.repeat(pose[None], frames + 1, axis=0)
    out[:, :, 0] += start_x
    out[:, :, 2] += speed * np.arange(frames + 1)[:, None]
    return out


def _tiny_cache() -> Cache:
    feats = [motion.features_from_positions(_walk(n, x, v)) for n, x, v in ((40, 0.0, 0.01), (30, 1.0, 0.02))]
    pair_a = motion.features_from_positions(_walk(35, 0.0, 0.01))
    pair_b = motion.features_from_positions(_walk(35, 1.5, 0.01))
    singles = [(feats[0], ["a person walks left"]), (feats[1], ["a person walks"])]
    synthetic = {
        "offset": [1.0, 0.0],
        "heading": 0.5,
        "interaction_texts": ["one walks left while the other walks"],
    }
    return cache_of(singles, (pair_a, pair_b), synthetic)


def test_single_samples_cover_every_person_with_valid_captions():
    cache = _tiny_cache()
    src = SampleSource(cache, "test", 1, seed=0)
    items = src.all_items()
    assert [s.key for s in items] == ["c0", "c1", "p0", "p0/partner"]
    for s in items:
        assert s.motion.shape[1:] == (1, 262)
        assert s.text in s.captions and s.person_texts == (s.text,) and s.interaction == ""
        start = motion.positions_from_features(s.motion[0, 0])
        assert np.allclose(start[0, [0, 2]], 0.0, atol=1e-5)  # canonical: pelvis over the origin
    assert [len(s.motion) for s in items] == [40, 30, 35, 35]


def test_mirrored_samples_carry_mirrored_captions():
    cache = _tiny_cache()
    src = SampleSource(cache, "test", 1, seed=0, mirror=True)
    texts = {src.make(0).text for _ in range(30)}
    assert texts == {"a person walks left", "a person walks right"}


def test_pair_samples_hold_two_people_and_the_interaction_caption():
    cache = _tiny_cache()
    src = SampleSource(cache, "test", 2, seed=0, real_fraction=0.5)
    assert len(src) == 2 and len(src.real) == 1
    real, synth = src.all_items()
    assert real.motion.shape == (35, 2, 262) and real.text == "two people walk together"
    assert set(real.person_texts) == {"the lead walks", "the follower walks"}
    assert synth.motion.shape == (30, 2, 262)  # the common length of the two clips
    assert synth.interaction == synth.text and synth.text in synth.captions
    # the two people stay apart (placed by the pair's offset), not on top of each other
    pos = motion.positions_from_features(synth.motion)
    assert np.linalg.norm(pos[0, 0, 0, [0, 2]] - pos[0, 1, 0, [0, 2]]) > 0.5
    with pytest.raises(ValueError):
        SampleSource(cache, "train", 2)


def _train_cache() -> Cache:
    cache = _tiny_cache()
    for c in [*cache.manifest.clips, *cache.manifest.synthetic_pairs]:
        c.split = "train"
    return cache


def _trainer(cache, tmp_path, steps: int):
    from core.eval.training import EvaluatorTrainer

    args = types.SimpleNamespace(
        seed=0,
        lr=1e-3,
        weight_decay=0.0,
        warmup=1,
        steps=steps,
        minutes=0,
        batch_size=3,
        save_minutes=60.0,
        log_every=1,
        accuracy_draws=1,
        cache="tiny",
        out=tmp_path / "ev",
        work=tmp_path / "work",
    )
    configs = {v: EvaluatorConfig.tiny(persons=p) for v, p in (("single", 1), ("pair", 2))}
    return EvaluatorTrainer(cache, args, configs=configs)


def test_trainer_saves_and_resumes(tmp_path):
    cache = _train_cache()
    first = _trainer(cache, tmp_path, steps=2)
    lines = []
    first.run(log=lines.append)
    assert first.step == 2 and any(line.startswith("evaluator step 2/2") for line in lines)
    saved = load_evaluators(tmp_path / "ev")
    assert saved.metadata["steps"] == 2 and saved.metadata["trained_on"] == "train split only"
    assert saved.metadata["held_out_accuracy"] == {"val": {}, "test": {}}  # no held-out clips here
    second = _trainer(cache, tmp_path, steps=3)
    assert second.resume() and second.step == 2
    for v in ("single", "pair"):
        for a, b in zip(second.models[v].state_dict().values(), first.models[v].state_dict().values()):
            assert torch.equal(a, b)
        assert second.optims[v].state  # Adam moments restored
    second.run(log=lines.append)
    assert load_evaluators(tmp_path / "ev").metadata["steps"] == 3


# --- the tables of core.eval.paper on constructed embeddings ------------------------------------------------


def test_retrieval_metrics_of_identical_embeddings():
    rng = np.random.default_rng(0)
    emb = rng.normal(size=(70, 6))
    out = metrics.retrieval_metrics(emb, emb.copy(), [32, 96], rng)
    assert out["top1@32"] == out["top2@32"] == out["top3@32"] == 1.0
    assert out["mm_dist"] == pytest.approx(0.0, abs=1e-6)
    assert "top1@96" not in out  # 70 < 96: not a full batch


def test_retrieval_metrics_of_unrelated_embeddings_are_near_chance():
    rng = np.random.default_rng(1)
    out = metrics.retrieval_metrics(rng.normal(size=(3200, 8)), rng.normal(size=(3200, 8)), [32], rng)
    assert out["top1@32"] == pytest.approx(1 / 32, abs=0.012)
    assert out["top3@32"] == pytest.approx(3 / 32, abs=0.02)


def test_retrieval_metrics_shuffle_keeps_the_pairs():
    """Text i stays paired with motion i through the shuffle: a constructed rank is kept."""
    rng = np.random.default_rng(2)
    text = np.eye(32) * 10
    motion_emb = text.copy()
    motion_emb[:16] = text[:16][::-1]  # the first 16 texts are nearest to another motion
    out = metrics.retrieval_metrics(text, motion_emb, [32], rng)
    assert out["top1@32"] == pytest.approx(0.5)


def test_set_metrics_against_constructed_values():
    rng = np.random.default_rng(3)
    emb = rng.normal(size=(64, 5))
    out = metrics.set_metrics(emb, emb, emb, [32], rng)
    assert out["fid"] == pytest.approx(0.0, abs=1e-8)
    assert out["top1@32"] == 1.0
    # Diversity with 64 pairs: both draws are permutations of the same 64 rows
    assert 0 < out["diversity"] < metrics.EMB_SCALE * 2 * np.abs(emb).max() * np.sqrt(5)
    shifted = metrics.set_metrics(emb, emb + 1.0, emb, [32], rng)
    assert shifted["fid"] == pytest.approx(metrics.EMB_SCALE**2 * 5, rel=1e-6)  # |6 * shift|^2 over 5 dims
    mm = np.repeat(emb[:4, None], 6, axis=1)
    assert metrics.set_metrics(emb, emb, emb, [32], rng, mm_emb=mm)["multimodality"] == 0.0
    mm += np.arange(6)[None, :, None]  # repeat r moved by r along every axis
    assert metrics.set_metrics(emb, emb, emb, [32], rng, mm_emb=mm)["multimodality"] > 0


def test_diversity_of_two_clusters_is_known():
    """Two far clusters, alternating rows: a pair draws across clusters about half of the time."""
    rng = np.random.default_rng(5)
    emb = np.zeros((400, 2))
    emb[1::2, 0] = 1.0
    out = metrics.set_metrics(emb, emb, emb, [32], rng)
    # each cross-cluster pair contributes 6 * 1 / 2 = 3; the share of such pairs is ~1/2
    assert out["diversity"] == pytest.approx(1.5, abs=0.3)


def _standing(frames: int, x: float = 0.0, lift: float = 0.0) -> np.ndarray:
    pose = rest_positions()
    pose[:, 1] += rest_pelvis_height() + lift
    pose[:, 0] += x
    return np.repeat(pose[None], frames, axis=0)


def test_physical_metrics_of_constructed_scenes():
    still = metrics.physical_metrics([[_standing(30)]])
    assert {k: still[k] for k in ("foot_skating", "floating", "penetration")} == dict.fromkeys(
        ("foot_skating", "floating", "penetration"), 0.0
    )
    assert still["bone_cm"] < 1e-9 and still["pelvis_speed"] == 0.0 and "facing_deg" not in still
    out = metrics.physical_metrics([[_standing(30), _standing(30, x=3.0, lift=0.5)]])
    assert out["floating"] == pytest.approx(0.5)  # one of the two people floats all the time
    assert out["interpenetration"] == 0.0  # 3 m apart
    sunk = metrics.physical_metrics([[_standing(30, lift=-0.3)]])
    assert sunk["penetration"] == 1.0
    overlap = metrics.physical_metrics(
        [[_standing(30), _standing(30)], [_standing(30), _standing(30, x=3.0)]]
    )
    assert overlap["interpenetration"] == pytest.approx(0.5)  # scene 1 always, scene 2 never
    three = metrics.physical_metrics([[_standing(30), _standing(30), _standing(30, x=3.0)]])
    assert three["interpenetration"] == pytest.approx(1 / 3)  # one of the three pairs overlaps


def test_aggregate_and_table():
    reps = [{"fid": 1.0, "top1@32": 0.5}, {"fid": 3.0, "top1@32": 0.7}, {"fid": 2.0}]
    agg = aggregate(reps)
    mean, ci = metrics.confidence_interval([1.0, 3.0, 2.0])
    assert agg["fid"] == Stat(mean, ci, 3)
    assert agg["top1@32"].n == 2 and agg["top1@32"].mean == pytest.approx(0.6)
    table = runner.markdown_table({"A": agg, "B": {}}, [("fid", "FID"), ("diversity", "Div")])
    lines = table.splitlines()
    assert lines[0] == "| Method | FID | Div |"
    assert lines[2] == f"| A | {mean:.3f} ± {ci:.3f} | – |"
    assert lines[3] == "| B | – | – |"
    cols = [c.key for c in paper.protocol_columns([32, 96])]
    assert cols[:6] == ["top1@32", "top2@32", "top3@32", "top1@96", "top2@96", "top3@96"]
    assert "multimodality" not in [c.key for c in paper.protocol_columns([32], with_mm=False)]


def test_features_of_generated_people_are_in_the_first_persons_frame():
    a, b = _walk(20, 2.0, 0.02), _walk(20, 4.0, 0.0)
    feats = runner.features_of([a, b])
    assert feats.shape == (20, 2, 262)
    pos = motion.positions_from_features(feats[0])  # [2, 22, 3] at frame 0
    assert np.allclose(pos[0, 0, [0, 2]], 0.0, atol=1e-6)
    assert np.linalg.norm(pos[1, 0, [0, 2]]) == pytest.approx(2.0, abs=1e-6)


def test_select_keeps_the_real_pairs_and_is_deterministic():
    chosen = select(100, 10, seed=3, always=2)
    assert chosen[:2] == [0, 1] and len(chosen) == 10 and len(set(chosen)) == 10
    assert chosen == select(100, 10, seed=3, always=2)
    assert sorted(select(5, None, seed=0)) == [0, 1, 2, 3, 4]


def test_generation_length_matches_the_real_clip():
    s = types.SimpleNamespace(motion=np.zeros((120, 1, 262)))
    assert paper.gen_frames(s) == 121
    s.motion = np.zeros((299, 1, 262))
    assert paper.gen_frames(s) == 300


# --- real data (slow) ------------------------------------------------------------------------------------


def _need(path: Path):
    if not path.exists():
        pytest.skip(f"{path} not found")


@pytest.mark.slow
def test_trained_evaluator_retrieves_real_test_clips_above_chance():
    _need(CACHE / "manifest.json")
    _need(EVALUATOR.with_suffix(".safetensors"))
    from core.eval.accuracy import held_out_accuracy

    acc = held_out_accuracy(load_evaluators(EVALUATOR), Cache.load(CACHE), "test", draws=1, batch_sizes=(32,))
    for variant in ("single", "pair"):
        row = acc[variant]["32"]
        assert row["top3"] > 2 * row["chance_top3"], (variant, row)


def _checkpoint() -> Path:
    for p in (
        REPO / "core" / "weights" / "freemotion_default.safetensors",
        REPO / "runs" / "stage2" / "last.safetensors",
        REPO / "runs" / "stage1" / "last.safetensors",
    ):
        if p.exists():
            return p
    pytest.skip("no FreeMotion checkpoint found")


@pytest.mark.slow
def test_evaluate_command_writes_the_report(tmp_path):
    _need(CACHE / "manifest.json")
    _need(EVALUATOR.with_suffix(".safetensors"))
    out = tmp_path / "RESULTS.md"
    argv = ["--checkpoint", str(_checkpoint()), "--max-clips", "2", "--replications", "1", "--steps", "2"]
    argv += ["--mm-prompts", "1", "--mm-repeats", "2", "--three-person-scenes", "1", "--out", str(out)]
    assert evaluate.main(argv) == 0
    text = out.read_text()
    for name in (paper.REAL_SINGLE, paper.GEN_PAIR, paper.ABL_DROPPED, paper.GEN_THREE):
        assert name in text
    import json

    result = json.loads((tmp_path / "results.json").read_text())
    assert result["counts"][paper.GEN_SINGLE] == 2
    assert result["aggregate"][paper.GEN_THREE]["interpenetration"]["n"] == 1
