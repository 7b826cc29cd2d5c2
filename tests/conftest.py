"""Shared fixtures: where the real data lives, and skipping cleanly where it does not."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("FREEMOTION_DATA", REPO.parent / "shared" / "data"))


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory) -> Path:
    """A small random FreeMotion checkpoint in the real file format (weights + config), with some
    weight in the zero-initialised output layers so samples are not all zeros."""
    import numpy as np
    import torch

    from core import motion
    from core.model.checkpoint import save_checkpoint
    from core.model.config import ModelConfig
    from core.model.freemotion import FreeMotion
    from core.text import MODEL_ID

    torch.manual_seed(0)
    model = FreeMotion(ModelConfig.tiny(text_dim=384))
    with torch.no_grad():
        for p in model.parameters():
            if p.abs().sum() == 0:
                p.normal_(0, 0.02)
    norm = motion.Normalizer(np.zeros(262, np.float32), np.ones(262, np.float32))
    weights, _config = save_checkpoint(
        tmp_path_factory.mktemp("ckpt") / "tiny", model, norm, MODEL_ID, {"stage": 2}
    )
    return weights


@pytest.fixture(scope="session")
def extension_zip(tmp_path_factory) -> Path:
    """The extension zip that build.py makes, built once for every add-on test of the run."""
    from addon_harness import build_zip

    return build_zip(tmp_path_factory.mktemp("dist"))


@pytest.fixture
def empty_scene():
    """Blender's empty factory scene, fresh for the test (real-bpy tests of the add-on's parts)."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    yield


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real data not found at {SHARED_DATA}")
    return SHARED_DATA


_EXIT_STATUS = {"status": 0}


def pytest_sessionfinish(session, exitstatus):
    _EXIT_STATUS["status"] = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    """bpy 4.5 as a module can deadlock in its C++ static destructors at interpreter exit (a
    condition variable of its delayed-close thread). Once everything is reported, leave without
    running them, keeping pytest's exit status."""
    if "bpy" in sys.modules:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT_STATUS["status"])
