"""``python -m core.export RUN_CHECKPOINT``: copy a trained checkpoint into core/weights as the
embedded default, stored in float16 (half the size; weights are cast back to float32 on load)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .generate import DEFAULT_NAME, WEIGHTS
from .model.checkpoint import load_checkpoint, save_checkpoint


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m core.export", description=__doc__)
    p.add_argument("checkpoint", type=Path)
    p.add_argument("--out", type=Path, default=WEIGHTS / DEFAULT_NAME)
    p.add_argument("--full", action="store_true", help="keep float32")
    args = p.parse_args(argv)
    ckpt = load_checkpoint(args.checkpoint)
    meta = {**ckpt.metadata, "exported_from": str(args.checkpoint)}
    weights, config = save_checkpoint(args.out, ckpt.model, ckpt, ckpt.text_encoder, meta, half=not args.full)
    print(f"wrote {weights} ({weights.stat().st_size / 1e6:.1f} MB) and {config}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
