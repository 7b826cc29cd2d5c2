"""``python -m freemotion_blender.cli teach``: learn a studio's motion library into a new checkpoint.

    python -m freemotion_blender.cli teach --library DIR --minutes M --out FILE.safetensors \\
        [--checkpoint BASE] [--threads N] [--overwrite]

Needs only core (no bpy): BVH files are read directly; FBX files are read inside Blender (the
panel's *Library* section). One progress line a few seconds with the time left; on failure one
``freemotion: error: …`` line and exit status 1. The result is used with ``--checkpoint FILE``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from ._core import load
from ._core import scene as core_scene

EVERY = 5.0  # seconds between progress lines


def _minutes(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and 0 < value <= 1440):
        raise argparse.ArgumentTypeError(f"minutes must be in (0, 1440], not {text}")
    return value


def parse_args(argv):
    parser = argparse.ArgumentParser(
        prog="python -m freemotion_blender.cli teach",
        description="Teach the model a folder of motion files (sub-folders named by action).",
    )
    parser.add_argument("--library", type=Path, required=True, help="the folder of BVH files")
    parser.add_argument("--minutes", type=_minutes, required=True, help="time budget, all included")
    parser.add_argument("--out", type=Path, required=True, help="the new checkpoint (.safetensors)")
    parser.add_argument("--checkpoint", type=Path, default=None, help="the base model (default: embedded)")
    parser.add_argument("--threads", type=int, default=0, help="CPU threads for torch (0: torch's default)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    parser.add_argument(
        "--snapshot-minutes",
        type=_minutes,
        nargs="*",
        default=(),
        help="also write <out>.<m>min.safetensors at these minutes (a learning curve)",
    )
    args = parser.parse_args(argv)
    if args.threads < 0:
        parser.error("--threads must be 0 or more")
    return args


class _Progress:
    def __init__(self):
        self.last = 0.0

    def __call__(self, p) -> None:
        now = time.time()
        if now - self.last < EVERY and p.fraction < 1.0:
            return
        self.last = now
        left = f"{int(p.seconds_left // 60)}:{int(p.seconds_left % 60):02d}"
        print(
            f"freemotion: teach {100 * p.fraction:3.0f}%, {left} left: {p.message}",
            file=sys.stderr,
            flush=True,
        )


def main(argv) -> int:
    args = parse_args(argv)
    teach = load("teach")
    try:
        report = teach.teach(
            args.library,
            args.out,
            args.minutes,
            base=args.checkpoint,
            progress=_Progress(),
            threads=args.threads,
            seed=args.seed,
            overwrite=args.overwrite,
            snapshot_minutes=tuple(args.snapshot_minutes),
        )
    except core_scene.GenerationError as exc:
        print(f"freemotion: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("freemotion: error: interrupted; nothing was written", file=sys.stderr)
        return 1
    for warning in report.warnings:
        print(f"freemotion: warning: {warning}", file=sys.stderr)
    print(
        f"freemotion: taught {len(report.actions)} actions ({', '.join(report.actions)}) from {report.clips} "
        f"clips ({report.motion_seconds / 60:.1f} min of motion) in {report.seconds / 60:.1f} min, "
        f"{report.steps} steps"
    )
    print(f"freemotion: wrote {report.out}; use it with --checkpoint {report.out}")
    return 0
