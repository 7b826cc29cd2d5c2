"""A character generated against a person who already moves: the CLI's --react-to reads a real
mocap take, keys it onto a rig of its own unchanged and writes everyone in one world frame."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from addon_harness import REPO, bpy_env

pytestmark = [pytest.mark.bpy, pytest.mark.slow]


def test_cli_react_to_keeps_the_given_take_and_adds_a_partner(tmp_path, shared_data):
    from core.given import positions_from_bvh

    lead = shared_data / "cmu-salsa" / "60" / "60_04_scaled.bvh.gz"
    out = tmp_path / "given"
    args = [sys.executable, "-m", "freemotion_blender.cli", "--react-to", str(lead)]
    args += ["--character", "a person dances salsa, following their partner's lead", "--seconds", "2"]
    args += ["--steps", "3", "--out", str(out / "s.blend"), "--bvh-dir", str(out / "bvh")]
    done = subprocess.run(args, cwd=REPO, env=bpy_env(tmp_path / "user"), capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    files = sorted((out / "bvh").glob("*.bvh"))
    assert [f.name for f in files] == ["01_given_1_60_04_scaled.bvh", "02_character_1.bvh"]
    given, written = positions_from_bvh(lead), positions_from_bvh(files[0])
    # Read back at the written file's frame time (0.033333 s): one frame fewer may fit.
    n = len(written)
    assert len(given) - 1 <= n <= len(given)
    assert np.abs(written[:, 0] - given[:n, 0]).max() < 5e-3  # the given pelvis is where it was
    partner = positions_from_bvh(files[1])
    assert len(partner) in (59, 60)  # 2 s, read back as above
    gap = partner[:, 0, [0, 2]] - given[: len(partner), 0, [0, 2]]
    assert np.linalg.norm(gap, axis=-1).mean() < 3.0  # beside it


def test_cli_react_to_a_missing_file_fails_with_one_line(tmp_path):
    args = [sys.executable, "-m", "freemotion_blender.cli", "--react-to", str(tmp_path / "none.bvh")]
    args += ["--character", "a person waves", "--out", str(tmp_path / "s.blend")]
    done = subprocess.run(args, cwd=REPO, env=bpy_env(tmp_path / "user"), capture_output=True, text=True)
    assert done.returncode == 1 and "no such file" in done.stderr
    assert not (tmp_path / "s.blend").exists()
