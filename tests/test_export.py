"""core.tools.export: a later stage 1's generation module under a stage-2 interaction module."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from core import motion
from core.model.checkpoint import load_checkpoint, save_checkpoint
from core.model.config import ModelConfig
from core.model.freemotion import FreeMotion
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
