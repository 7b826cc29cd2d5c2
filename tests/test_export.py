"""core.tools.export: a later stage 1's generation module under a stage-2 interaction module."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from core import motion
from core.model.checkpoint import load_checkpoint, save_checkpoint
from core.model.config import ModelConfig
from core.model.freemotion import SPATIAL_MODULES, FreeMotion
from core.text import MODEL_ID
from core.tools import export


def _checkpoint(path, seed: int, std: float = 1.0):
    torch.manual_seed(seed)
    model = FreeMotion(ModelConfig.tiny(text_dim=384))
    with torch.no_grad():
        for p in model.parameters():
            p.normal_(0, 0.02)
    norm = motion.Normalizer(np.zeros(262, np.float32), np.full(262, std, np.float32))
    return save_checkpoint(path, model, norm, MODEL_ID, {"stage": 2, "steps": seed})[0]


def test_the_generation_module_is_swapped_and_the_interaction_module_kept(tmp_path):
    pairs, single = _checkpoint(tmp_path / "pairs", 1), _checkpoint(tmp_path / "single", 2)
    out = tmp_path / "merged"
    assert export.main([str(pairs), "--generation-from", str(single), "--full", "--out", str(out)]) == 0
    merged, a, b = (load_checkpoint(p) for p in (out.with_suffix(".safetensors"), pairs, single))
    for key, value in merged.model.state_dict().items():
        source = b if key.startswith("generation.") else a
        assert torch.equal(value, source.model.state_dict()[key]), key
    assert merged.metadata["generation_from"] == str(single)


def test_modules_of_different_normalisers_are_not_mixed(tmp_path):
    pairs, single = _checkpoint(tmp_path / "pairs", 1), _checkpoint(tmp_path / "single", 2, std=2.0)
    with pytest.raises(SystemExit, match="normalisers"):
        export.main([str(pairs), "--generation-from", str(single), "--out", str(tmp_path / "x")])


def _control_checkpoint(path, base_path):
    """A stage-3 checkpoint: ``base_path``'s generation module plus a control branch of its own."""
    base = load_checkpoint(base_path)
    model = base.model.with_control_branch()
    with torch.no_grad():
        for name, p in model.named_parameters():
            if name.split(".")[0] in SPATIAL_MODULES:
                p.normal_(0, 0.02)
    return save_checkpoint(path, model, base, MODEL_ID, {"stage": 3, "steps": 9})[0]


def test_the_control_branch_is_added_and_both_inputs_stay_as_they_were(tmp_path):
    pairs = _checkpoint(tmp_path / "pairs", 1)
    control = _control_checkpoint(tmp_path / "control", pairs)
    base, branch = load_checkpoint(pairs), load_checkpoint(control)
    before = {k: v.clone() for k, v in base.model.state_dict().items()}
    merged = export.merge_control(base.model, branch)
    assert merged.has_control_branch and not base.model.has_control_branch
    assert all(torch.equal(v, before[k]) for k, v in base.model.state_dict().items())
    for key, value in merged.state_dict().items():
        source = branch.model if key.split(".")[0] in SPATIAL_MODULES else base.model
        assert torch.equal(value, source.state_dict()[key]), key


def test_a_control_branch_of_another_generation_module_is_refused(tmp_path):
    pairs, other = _checkpoint(tmp_path / "pairs", 1), _checkpoint(tmp_path / "other", 3)
    control = _control_checkpoint(tmp_path / "control", other)
    with pytest.raises(SystemExit, match="different generation modules"):
        export.main([str(pairs), "--control-from", str(control), "--out", str(tmp_path / "x")])


def test_swapping_then_merging_gives_the_swapped_module_with_the_branch(tmp_path):
    pairs, single = _checkpoint(tmp_path / "pairs", 1), _checkpoint(tmp_path / "single", 2)
    control = _control_checkpoint(tmp_path / "control", single)
    out = tmp_path / "merged"
    argv = [str(pairs), "--generation-from", str(single), "--control-from", str(control), "--full"]
    assert export.main([*argv, "--out", str(out)]) == 0
    merged = load_checkpoint(out.with_suffix(".safetensors"))
    a, b, c = (load_checkpoint(p).model.state_dict() for p in (pairs, single, control))
    for key, value in merged.model.state_dict().items():
        top = key.split(".")[0]
        source = c if top in SPATIAL_MODULES else b if top == "generation" else a
        assert torch.equal(value, source[key]), key
