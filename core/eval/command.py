"""The command line both reports (``python -m core.tools.evaluate`` and
``python -m core.tools.control_eval``) share: the common arguments, the start of a run (threads,
cache, checkpoint) and the files a result is written to, with paths shown relative to the
repository."""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def parser(prog: str, doc: str) -> argparse.ArgumentParser:
    """The arguments both reports take; each adds its own and its output names (:func:`outputs`)."""
    p = argparse.ArgumentParser(prog=prog, description=doc.split("\n\n")[0])
    p.add_argument("--checkpoint", type=Path, required=True)
    p.add_argument("--split", default="test")
    p.add_argument("--cache", type=Path, default=REPO / "cache" / "dataset")
    p.add_argument("--evaluator", type=Path, default=REPO / "core" / "weights" / "evaluator")
    p.add_argument("--steps", type=int, default=20, help="DDIM steps (the paper: 50)")
    p.add_argument("--guidance", type=float, help="classifier-free guidance (default: the checkpoint's)")
    p.add_argument("--threads", type=int, default=1, help="CPU threads for torch")
    return p


def outputs(p: argparse.ArgumentParser, markdown: str, json_name: str) -> None:
    p.add_argument("--out", type=Path, default=REPO / "docs" / markdown)
    p.add_argument("--json", type=Path, help=f"default: {json_name} beside --out")
    p.set_defaults(json_name=json_name)


def parse(p: argparse.ArgumentParser, argv=None) -> argparse.Namespace:
    """The arguments, with ``argv`` kept (the report quotes its command) and --json defaulted."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = p.parse_args(argv)
    args.argv = argv
    if args.json is None:
        args.json = args.out.with_name(args.json_name)
    return args


def start_run(args, log=None):
    """(log, start time, dataset cache, generator) of a report: threads set, the cache and the
    checkpoint loaded."""
    import torch

    from ..data.dataset import Cache
    from ..generate import Generator

    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    torch.set_num_threads(max(1, args.threads))
    return log, time.time(), Cache.load(args.cache), Generator(args.checkpoint)


def write(result, markdown: str, out: Path, json_path: Path) -> None:
    """The result as JSON at ``json_path`` and its markdown report at ``out``."""
    out.parent.mkdir(parents=True, exist_ok=True)
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(result.to_json(), indent=2, default=float) + "\n", encoding="utf-8")
    out.write_text(markdown, encoding="utf-8")


def shown(path) -> str:
    """A path relative to the repository where it lies inside it (for the report)."""
    path = Path(path).resolve()
    try:
        return str(path.relative_to(REPO))
    except ValueError:
        return str(path)


def sha256(path: Path, digits: int = 12) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:digits]
