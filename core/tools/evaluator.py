"""``python -m core.tools.evaluator train|accuracy``: train the contrastive evaluator
(core.eval.network) on the train split, or report its held-out retrieval accuracy.

``python -m core.tools.evaluator train --cache cache/dataset --out core/weights/evaluator --minutes 12``
trains (``--resume`` continues); ``python -m core.tools.evaluator accuracy`` reports held-out retrieval.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from ..eval.accuracy import format_accuracy, held_out_accuracy
from ..eval.network import load_evaluators
from ..eval.training import EvaluatorTrainer

REPO = Path(__file__).resolve().parents[2]


def parse_args(argv=None):
    p = argparse.ArgumentParser(prog="python -m core.tools.evaluator", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train", help="train both evaluator variants on the train split")
    t.add_argument("--cache", type=Path, default=REPO / "cache" / "dataset")
    t.add_argument("--out", type=Path, default=REPO / "core" / "weights" / "evaluator")
    t.add_argument(
        "--work", type=Path, default=REPO / "runs" / "evaluator", help="optimiser state for --resume"
    )
    t.add_argument("--minutes", type=float, default=12.0, help="wall-clock budget of this invocation")
    t.add_argument("--steps", type=int, default=600, help="total steps (sets the cosine schedule)")
    t.add_argument("--batch-size", type=int, default=64)
    t.add_argument("--lr", type=float, default=5e-4)
    t.add_argument("--weight-decay", type=float, default=1e-2)
    t.add_argument("--warmup", type=int, default=50)
    t.add_argument("--save-minutes", type=float, default=3.0)
    t.add_argument("--log-every", type=int, default=10)
    t.add_argument("--accuracy-draws", type=int, default=5)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--threads", type=int, default=1, help="CPU threads for torch (the CPU is shared)")
    t.add_argument("--resume", action="store_true")
    a = sub.add_parser("accuracy", help="held-out retrieval accuracy of trained weights")
    a.add_argument("--cache", type=Path, default=REPO / "cache" / "dataset")
    a.add_argument("--weights", type=Path, default=REPO / "core" / "weights" / "evaluator")
    a.add_argument("--split", default="test")
    a.add_argument("--draws", type=int, default=10)
    a.add_argument("--seed", type=int, default=0)
    a.add_argument("--threads", type=int, default=1)
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    from ..data.cache import Cache

    torch.set_num_threads(max(1, args.threads))
    cache = Cache.load(args.cache)
    if args.command == "train":
        trainer = EvaluatorTrainer(cache, args)
        if args.resume and trainer.resume():
            print(f"resumed from step {trainer.step}", flush=True)
        trainer.run(log=lambda s: print(s, flush=True))
        return 0
    evaluators = load_evaluators(args.weights)
    acc = {args.split: held_out_accuracy(evaluators, cache, args.split, draws=args.draws, seed=args.seed)}
    print(format_accuracy(acc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
