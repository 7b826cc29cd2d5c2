"""The control evaluation (core.eval.control): its numbers on constructed arrays, its generation on a
tiny random model and a tiny synthetic cache, and (slow) one smoke pass on the real cache."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from eval_inputs import cache_of

from core import generate, motion
from core.data.cache import Cache
from core.eval import control as ce
from core.eval import metrics
from core.eval.command import sha256
from core.eval.network import Evaluator, EvaluatorConfig, Evaluators
from core.eval.results import Stat, to_json
from core.eval.runner import Runner, markdown_table
from core.eval.samples import held_out_clips, held_out_pair, pelvis_path
from core.model.checkpoint import save_checkpoint
from core.model.config import ModelConfig
from core.model.control import ControlSignal, explicit_guidance
from core.model.freemotion import FreeMotion
from core.skeleton import rest_pelvis_height, rest_positions
from core.text import MODEL_ID
from core.tools import control_eval

REPO = Path(__file__).resolve().parents[1]
CACHE = REPO / "cache" / "dataset"
STAGE1 = REPO / "core" / "weights" / "freemotion_default.safetensors"  # the committed default
EVALUATOR = REPO / "core" / "weights" / "evaluator"


# --- constructed arrays -----------------------------------------------------------------------------------


def _pelvis_only(path_xz: np.ndarray, height: float = 0.9) -> np.ndarray:
    """Joints [F, 22, 3] whose pelvis runs along ``path_xz`` [F, 2] (the other joints are unused)."""
    pos = np.zeros((len(path_xz), 22, 3))
    pos[:, 0, 0], pos[:, 0, 1], pos[:, 0, 2] = path_xz[:, 0], height, path_xz[:, 1]
    return pos


def test_a_known_offset_gives_that_error():
    rng = np.random.default_rng(0)
    path_a, path_b = rng.normal(size=(10, 2)), rng.normal(size=(20, 2))
    off_b = np.tile([0.03, 0.04], (20, 1))  # 5 cm
    off_b[:5] = [0.3, 0.0]  # 30 cm on five frames
    off_b[5] = [0.0, 0.6]  # 60 cm on one
    gen = [_pelvis_only(path_a + [0.03, 0.04], height=1.3), _pelvis_only(path_b + off_b)]
    full = [np.ones(10, bool), np.ones(20, bool)]
    out = ce.control_metrics(gen, [path_a, path_b], full)
    mean_b = (14 * 5 + 5 * 30 + 60) / 20
    assert out["pelvis_cm"] == pytest.approx((5 + mean_b) / 2)  # per sequence, then averaged; height ignored
    assert out["max_cm"] == pytest.approx(60)
    assert out["frame_fail@0.2"] == pytest.approx((0 + 6 / 20) / 2)
    assert out["frame_fail@0.5"] == pytest.approx((0 + 1 / 20) / 2)
    assert out["sequence_fail@0.2"] == out["sequence_fail@0.5"] == 0.5
    # Only controlled frames count: without the 60 cm frame nothing is beyond 50 cm.
    masked = [np.ones(10, bool), np.arange(20) != 5]
    out = ce.control_metrics(gen, [path_a, path_b], masked)
    assert out["pelvis_cm"] == pytest.approx((5 + (14 * 5 + 5 * 30) / 19) / 2)
    assert out["frame_fail@0.5"] == out["sequence_fail@0.5"] == 0.0
    # The same numbers as core.eval.metrics on one sequence.
    ref = metrics.pelvis_path_error(gen[1][None], path_b[None])
    assert ce.control_metrics(gen[1:], [path_b], full[1:])["pelvis_cm"] == pytest.approx(100 * ref.mean_error)


def test_waypoints_and_masked_paths():
    m = ce.waypoint_mask(100)
    assert m.sum() == 5 and m[0] and m[-1]
    assert np.diff(np.flatnonzero(m)).min() >= 24  # evenly spread
    assert ce.waypoint_mask(3).all()
    path = np.arange(20.0).reshape(10, 2)
    p = ce.masked_path(path, ce.waypoint_mask(10))
    assert np.array_equal(np.isfinite(p).all(1), ce.waypoint_mask(10))
    assert np.array_equal(p[ce.waypoint_mask(10)], path[ce.waypoint_mask(10)])
    assert ce.masked_path(path, np.zeros(10, bool)) is None


def test_pelvis_path_reads_the_features():
    walk = _walk(40, 0.5, 0.02)
    feats = motion.features_from_positions(walk)
    assert np.allclose(pelvis_path(feats), walk[:-1, 0][:, [0, 2]], atol=1e-6)


def test_realism_metrics_of_constructed_embeddings():
    rng = np.random.default_rng(1)
    real = rng.normal(size=(8, 6))
    shift = np.zeros(6)
    shift[2] = 0.5
    out = ce.realism_metrics(real, real + shift, real, real, batch_size=8, rng=rng, none_emb=real)
    assert out["emb_to_real"] == pytest.approx(0.5) and out["emb_shift"] == pytest.approx(0.5)
    same = ce.realism_metrics(real, real, real, real, batch_size=8, rng=rng)
    assert same["top3"] == 1.0 and same["top1"] == 1.0  # every caption is nearest its own motion
    assert abs(same["fid"]) < 1e-6 and same["emb_to_real"] == 0.0 and "emb_shift" not in same
    assert "top3" not in ce.realism_metrics(real[:3], real[:3], real[:3], real, batch_size=3, rng=rng)


def _agg(pelvis_cm: float, delta: float) -> dict:
    return {"pelvis_cm": Stat(pelvis_cm, 0.1, 2), "skating_delta": Stat(delta, 0.0, 2)}


def test_goal():
    assert ce.goal({"both": _agg(2.9, 0.01)}, "both").met
    g = ce.goal({"both": _agg(3.1, 0.01)}, "both")
    assert not g.met and not g.pelvis_ok and g.skating_ok
    g = ce.goal({"both": _agg(1.0, 0.03)}, "both")
    assert not g.met and g.pelvis_ok and not g.skating_ok
    assert not ce.goal({}, "both").met
    assert to_json(ce.goal({}, "both")) == {"setting": "both", "met": False, "why": "not evaluated"}
    assert "**met**" in ce._goal_line(ce.goal({"both": _agg(2.0, -0.1)}, "both"), "x")


def test_table_cells():
    rows = {"none": {"pelvis_cm": Stat(12.345, 0.5, 2)}, "real": {}}
    lines = markdown_table(rows, [("pelvis_cm", "Err", 2), ("fid", "FID", 1)], "Setting").splitlines()
    assert lines[0] == "| Setting | Err | FID |"
    assert lines[2] == "| none | 12.35 ± 0.50 | – |"
    assert lines[3] == "| real | – | – |"


def test_an_empty_control_leaves_the_explicit_hook_alone():
    x0 = torch.randn(2, 12, 262)
    signal = ControlSignal(torch.zeros(12, 2), torch.zeros(12, dtype=torch.bool))
    hook = explicit_guidance(signal, np.zeros(262), np.ones(262), steps=4)
    assert torch.equal(hook(x0, 3, 0), x0)


# --- a tiny model and a tiny cache --------------------------------------------------------------------------


def _walk(frames: int, start_x: float, speed: float, turn: float = 0.0) -> np.ndarray:
    """Rest-pose joints [frames + 1, 22, 3] gliding along a (curved) line."""
    pose = rest_positions()
    pose[:, 1] += rest_pelvis_height()
    n = frames + 1
    out = np.repeat(pose[None], n, axis=0)
    heading = turn * np.arange(n) / n
    out[:, :, 0] += start_x + np.cumsum(speed * np.sin(heading))[:, None]
    out[:, :, 2] += np.cumsum(speed * np.cos(heading))[:, None]
    return out


def _tiny_cache(with_real_pair: bool = True) -> Cache:
    specs = [(40, 0.0, 0.02, 1.0), (36, 1.0, 0.03, -1.5), (20, 0.0, 0.01, 0.0), (45, 0.3, 0.015, 0.5)]
    feats = [motion.features_from_positions(_walk(*s)) for s in specs]
    pair_a = motion.features_from_positions(_walk(35, 0.0, 0.01))
    pair_b = motion.features_from_positions(_walk(35, 1.5, 0.02, 1.0))
    singles = [(f, [f"a person walks {i}"]) for i, f in enumerate(feats)]
    synthetic = {
        "offset": [1.0, 0.5],
        "heading": 0.5,
        "interaction_texts": ["one walks while the other walks"],
    }
    return cache_of(singles, (pair_a, pair_b), synthetic, with_real_pair, np.float32)


def _checkpoint(folder: Path, name: str, branch: bool) -> Path:
    torch.manual_seed(0)
    model = FreeMotion(ModelConfig.tiny(text_dim=384, control_branch=branch))
    with torch.no_grad():  # zero-initialised layers get weight, so every module acts on the output
        for p in model.parameters():
            if p.abs().sum() == 0:
                p.normal_(0, 0.02)
    norm = motion.Normalizer(np.zeros(262, np.float32), np.ones(262, np.float32))
    save_checkpoint(folder / name, model, norm, MODEL_ID, {"stage": 3 if branch else 2, "steps": 0})
    return (folder / name).with_suffix(".safetensors")


@pytest.fixture(scope="module")
def generators(tmp_path_factory):
    folder = tmp_path_factory.mktemp("ckpt")
    return {
        "branch": generate.Generator(_checkpoint(folder, "branch", True)),
        "plain": generate.Generator(_checkpoint(folder, "plain", False)),
    }


def _evaluators() -> Evaluators:
    torch.manual_seed(0)
    return Evaluators(
        Evaluator(EvaluatorConfig.tiny()).eval(), Evaluator(EvaluatorConfig.tiny(persons=2)).eval()
    )


def test_test_clips_and_pairs():
    cache = _tiny_cache()
    clips, skipped = held_out_clips(cache, "test", None, seed=0)
    assert skipped == 1 and sorted(c.key for c in clips) == ["c0", "c1", "c3"]  # 20 frames too short
    for c in clips:
        assert np.allclose(c.path[0], 0.0, atol=1e-6)  # the crop's canonical frame
        assert np.allclose(c.path, pelvis_path(c.features))
    short, _ = held_out_clips(cache, "test", None, seed=0, max_frames=30)
    assert all(c.frames == 30 for c in short)
    pair = held_out_pair(cache, "test", seed=0)
    assert pair.real and pair.key == "p0" and pair.texts == ("the lead walks", "the follower walks")
    assert np.allclose(pair.paths[0][0], 0.0, atol=1e-6)
    assert np.linalg.norm(pair.paths[1][0]) == pytest.approx(1.5, abs=1e-3)  # partner stays beside
    synthetic = held_out_pair(_tiny_cache(with_real_pair=False), "test", seed=0)
    assert not synthetic.real and synthetic.key == "c0+c1" and synthetic.frames == 36
    assert held_out_pair(cache, "train", seed=0) is None


def test_explicit_control_strictly_lowers_the_pelvis_error(generators):
    runner = Runner(generators["plain"], steps=3, guidance=3.5)
    clips, _ = held_out_clips(_tiny_cache(), "test", None, seed=0)
    for c in clips:
        free = ce.person(runner, c.text, c.frames, None, 5, "none")
        for mask in (np.ones(c.frames, bool), ce.waypoint_mask(c.frames)):
            steered = ce.person(runner, c.text, c.frames, ce.masked_path(c.path, mask), 5, "explicit")
            before = ce.control_metrics([free], [c.path], [mask])["pelvis_cm"]
            after = ce.control_metrics([steered], [c.path], [mask])["pelvis_cm"]
            assert after < before and after < 1.0


def test_a_mask_without_controlled_frames_gives_the_uncontrolled_result(generators):
    runner = Runner(generators["branch"], steps=3, guidance=3.5)
    c = held_out_clips(_tiny_cache(), "test", None, seed=0)[0][0]
    free = ce.person(runner, c.text, c.frames, None, 2, "none")
    empty = ce.masked_path(c.path, np.zeros(c.frames, bool))
    for setting in ("explicit", "implicit", "both"):
        assert np.array_equal(ce.person(runner, c.text, c.frames, empty, 2, setting), free)
    # ... while a controlled frame does change it (the comparison is not vacuous).
    one = np.zeros(c.frames, bool)
    one[-1] = True
    steered = ce.person(runner, c.text, c.frames, ce.masked_path(c.path, one), 2, "both")
    assert not np.array_equal(steered, free)


def test_the_whole_evaluation_on_a_tiny_model(generators):
    cache = _tiny_cache()
    lines = []
    result = ce.evaluate_control(
        generators["branch"],
        cache,
        _evaluators(),
        max_clips=3,
        steps=2,
        seeds=2,
        batch_size=3,
        log=lines.append,
    )
    assert any("clip 3/3" in s for s in lines) and any("two people" in s for s in lines)
    assert result.settings.settings == ["none", "explicit", "implicit", "both"]
    for v in ce.VARIANTS:
        rows = result.aggregate[v]
        assert set(rows) == set(ce.SETTINGS)
        assert rows["explicit"]["pelvis_cm"].mean < rows["none"]["pelvis_cm"].mean
        assert rows["both"]["pelvis_cm"].mean < rows["none"]["pelvis_cm"].mean
        assert rows["none"]["skating_delta"].mean == 0.0 and rows["none"]["pelvis_cm"].n == 2
        assert "fid" in rows["both"] and "emb_shift" in rows["both"] and "emb_shift" not in rows["none"]
    # The aggregate is the mean over the per-seed rows.
    per_seed = [rep["path"]["both"]["pelvis_cm"] for rep in result.replications]
    assert result.aggregate["path"]["both"]["pelvis_cm"].mean == pytest.approx(np.mean(per_seed))
    # The goal is checked on the product default.
    assert result.goal_setting == "explicit" and result.goal["path"].setting == "explicit"
    pair = result.pair
    assert pair.real and pair.person1_identical and pair.person2_changed
    assert pair.aggregate["explicit"]["p2_pelvis_cm"].mean < pair.aggregate["none"]["p2_pelvis_cm"].mean
    json.dumps(result.to_json(), default=float)
    report = ce.build_report(result)
    assert "| both |" in report and "## Goal" in report and "bit-identical" in report
    assert result.checkpoint.sha256 == sha256(generators["branch"].path, 64)


def test_without_a_control_branch_only_explicit_is_evaluated(generators):
    result = ce.evaluate_control(
        generators["plain"],
        _tiny_cache(),
        None,
        max_clips=2,
        steps=2,
        seeds=1,
        pairs=False,
        log=lambda s: None,
    )
    assert result.settings.settings == ["none", "explicit"]
    assert set(result.aggregate["path"]) == {"none", "explicit"}
    assert result.goal_setting == "explicit" and "no control branch" in result.branch_note
    assert "fid" not in result.aggregate["path"]["none"] and result.pair is None
    report = ce.build_report(result)
    assert "| implicit |" not in report and "no control branch" in report


# --- the real cache and checkpoint ----------------------------------------------------------------------


@pytest.mark.slow
def test_smoke_on_the_real_cache(tmp_path):
    if not (CACHE / "manifest.json").exists() or not STAGE1.exists():
        pytest.skip("needs the dataset cache (python -m core.tools.data build)")
    out = tmp_path / "CONTROL.md"
    argv = [
        "--checkpoint",
        str(STAGE1),
        "--max-clips",
        "1",
        "--steps",
        "2",
        "--seeds",
        "1",
        "--out",
        str(out),
    ]
    if not EVALUATOR.with_suffix(".safetensors").exists():
        argv.append("--no-realism")
    assert control_eval.main(argv) == 0
    result = json.loads(out.with_name("control.json").read_text())
    assert result["aggregate"]["path"]["explicit"]["pelvis_cm"]["mean"] < 3.0
    if result["pair"] is not None:
        assert result["pair"]["person1_identical"]
    assert "## Goal" in out.read_text()
