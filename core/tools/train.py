"""``python -m core.tools.train``: stage 1 (generation module), stage 2 (interaction module) or stage 3
(the spatial control branch) of the model's training (core.training).

Multi-GPU: ``torchrun --nproc_per_node N -m core.tools.train …`` runs one process a GPU.
"""

from __future__ import annotations

import sys

import torch

from ..training import Diverged, Trainer, parse_args


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    trainer = Trainer(args)
    try:
        trainer.run()
    except Diverged as e:
        print(f"error: {e}", file=sys.stderr, flush=True)
        return 1
    finally:
        trainer.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
