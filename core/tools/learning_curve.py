"""One point of a training run's learning curve: one-person metrics of a checkpoint on the
validation split (64 clips, 20 steps, one replication), and the largest attention logit of each of
its attentions (``training_state.attention_logits``: the sign of a coming runaway), appended as a
JSON line to ``--log``.

    python -m core.tools.learning_curve runs/stage1/last.safetensors --log runs/stage1/curve.jsonl

The checkpoint is copied first, so a run that writes it meanwhile cannot change what is measured.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

from ..eval import paper
from ..model.checkpoint import load_checkpoint
from ..training_state import attention_logits


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m core.tools.learning_curve", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("checkpoint", type=Path)
    p.add_argument("--log", type=Path, required=True)
    p.add_argument("--label", default="")
    p.add_argument("--clips", type=int, default=64)
    p.add_argument("--eta", type=float, help="DDIM's η (default: the product's)")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        ckpt = Path(tmp) / "ckpt.safetensors"
        shutil.copy(args.checkpoint, ckpt)
        shutil.copy(args.checkpoint.with_suffix(".json"), ckpt.with_suffix(".json"))
        loaded = load_checkpoint(ckpt)
        meta, logits = loaded.metadata, attention_logits(loaded.model.generation)
        evaluation = paper.parse_args([
            "--checkpoint", str(ckpt), "--split", "val", "--no-pairs", "--replications", "1",
            "--max-clips", str(args.clips), "--mm-prompts", "2", "--mm-repeats", "2",
            "--three-person-scenes", "0", "--out", str(Path(tmp) / "eval.md"), "--log-every", "1000",
        ] + ([] if args.eta is None else ["--eta", str(args.eta)]))  # fmt: skip
        result = paper.run(evaluation)
    gen = {k: round(v.mean, 4) for k, v in result.aggregate[paper.GEN_SINGLE].items()}
    point = {
        "label": args.label or str(args.checkpoint),
        "steps": meta.get("steps"),
        "samples": (meta.get("steps") or 0) * (meta.get("batch_size") or 0),
        "train_minutes": round((meta.get("train_seconds") or 0) / 60, 1),
        "eta": evaluation.eta,
        **{k: gen[k] for k in ("top3@32", "fid", "mm_dist", "foot_skating", "diversity") if k in gen},
        "largest_attention_logit": max(logits.values()),
        "attention_logits": logits,
    }
    with open(args.log, "a") as f:
        f.write(json.dumps(point) + "\n")
    print(json.dumps(point))
    return 0


if __name__ == "__main__":
    sys.exit(main())
