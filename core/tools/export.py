"""``python -m core.tools.export RUN_CHECKPOINT [--control-from STAGE3] [--generation-from STAGE1]``.

Copies a trained checkpoint into core/weights, stored in float16 (half the size; weights are cast
back to float32 on load). Stage 2 and stage 3 both start from stage 1 and keep its generation
module frozen, so they can be trained side by side and merged here: ``--control-from`` adds the
stage-3 control branch to a stage-2 model, after checking both share one generation module.
``--generation-from`` puts a later stage-1 run's generation module under a stage-2 model's
interaction module: the start of a stage 2 (``--keep-interaction``) that re-fits the interaction
module to it, which saves training one from a fresh copy.
"""

from __future__ import annotations

import argparse
import copy
import sys
from pathlib import Path

import numpy as np
import torch

from ..generate import DEFAULT_NAME, WEIGHTS
from ..model.checkpoint import load_checkpoint, save_checkpoint
from ..model.freemotion import SPATIAL_MODULES


def merge_control(base, control):
    """The model ``base`` (stage 2) plus the checkpoint ``control``'s branch (stage 3) as a new
    model; ``base`` is left as it was."""
    gen_a, gen_b = base.generation.state_dict(), control.model.generation.state_dict()
    differ = [k for k in gen_a if not torch.equal(gen_a[k], gen_b[k])]
    if differ:
        raise SystemExit(f"the checkpoints have different generation modules ({len(differ)} tensors differ)")
    model = copy.deepcopy(base).with_control_branch()
    branch = {k: v for k, v in control.model.state_dict().items() if k.split(".")[0] in SPATIAL_MODULES}
    missing, unexpected = model.load_state_dict(branch, strict=False)
    assert not unexpected and not any(k.split(".")[0] in SPATIAL_MODULES for k in missing)
    return model.eval()


def swap_generation(base, generation):
    """A copy of the checkpoint ``base``'s model with the checkpoint ``generation``'s generation
    module (the two must share a normaliser); ``base`` is left as it was."""
    if not (np.array_equal(base.mean, generation.mean) and np.array_equal(base.std, generation.std)):
        raise SystemExit("the checkpoints were trained on different normalisers; their modules do not mix")
    model = copy.deepcopy(base.model)
    model.generation.load_state_dict(generation.model.generation.state_dict())
    return model.eval()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m core.tools.export", description=__doc__)
    p.add_argument("checkpoint", type=Path)
    p.add_argument("--control-from", type=Path, help="a stage-3 checkpoint whose control branch to add")
    p.add_argument("--generation-from", type=Path, help="a stage-1 checkpoint whose generation module to use")
    p.add_argument("--out", type=Path, default=WEIGHTS / DEFAULT_NAME)
    p.add_argument("--full", action="store_true", help="keep float32")
    args = p.parse_args(argv)
    ckpt = load_checkpoint(args.checkpoint)
    model, meta = ckpt.model, {**ckpt.metadata, "exported_from": str(args.checkpoint)}
    if args.generation_from:
        generation = load_checkpoint(args.generation_from)
        model = swap_generation(ckpt, generation)
        meta["generation_module"] = {k: generation.metadata.get(k) for k in ("stage", "steps", "init")}
        meta["generation_from"] = str(args.generation_from)
    if args.control_from:
        control = load_checkpoint(args.control_from)
        model = merge_control(model, control)
        keys = ("stage", "steps", "train_seconds", "init")
        meta["control_branch"] = {k: control.metadata.get(k) for k in keys}
        meta["control_from"] = str(args.control_from)
    weights, config = save_checkpoint(args.out, model, ckpt, ckpt.text_encoder, meta, half=not args.full)
    print(f"wrote {weights} ({weights.stat().st_size / 1e6:.1f} MB) and {config}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
