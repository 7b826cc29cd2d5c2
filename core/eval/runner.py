"""What both reports (``python -m core.tools.evaluate`` and ``python -m core.tools.control_eval``)
share: their common command-line arguments, the start of a run, generation through the product API
(core.generate.Generator) with its time counted, replication seeds, the generated joints as
evaluator input, and the markdown tables the results are rendered into."""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .. import motion
from ..motion import recanonicalize
from .results import Stat, Timer

REPO = Path(__file__).resolve().parents[2]


# --- the command line ------------------------------------------------------------------------------------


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


# --- generation ------------------------------------------------------------------------------------------


def replication_seed(seed: int, rep: int) -> int:
    """The base seed of replication ``rep``: data draws and generation seeds derive from it."""
    return seed + 1_000_003 * rep


def features_of(positions: list[np.ndarray]) -> np.ndarray:
    """Generated joints [F, 22, 3] per person (one shared frame) -> evaluator input [F-1, P, 262],
    re-expressed in the first person's canonical frame as the real samples are."""
    feats = [motion.features_from_positions(p) for p in positions]
    return np.stack(recanonicalize(*feats), 1)


@dataclass
class Runner:
    """Generation through the product API (core.generate.Generator), its time counted per kind of
    scene. ``control`` (explicit, implicit) sets the path guidances; None leaves the product's
    defaults."""

    generator: object
    steps: int
    guidance: float
    strength: float = 1.0
    timers: dict[str, Timer] = field(default_factory=dict)

    def scene(
        self,
        texts: list[str],
        frames: int,
        seeds: list[int],
        what: str,
        interaction: str = "",
        paths: list[np.ndarray | None] | None = None,
        control: tuple[bool, bool] | None = None,
    ) -> list[np.ndarray]:
        """Joints [frames, 22, 3] per person; ``paths`` as PersonSpec.path (None: free)."""
        from ..scene import PersonSpec, SamplerSettings, SceneRequest

        paths = paths or [None] * len(texts)
        people = [PersonSpec(t, frames, path=p, seed=s) for t, p, s in zip(texts, paths, seeds, strict=True)]
        extra = {}
        if control is not None:
            extra = {"explicit_control": control[0], "implicit_control": control[1]}
            extra["control_strength"] = self.strength
        settings = SamplerSettings(steps=self.steps, guidance_scale=self.guidance, seed=seeds[0], **extra)
        t0 = time.perf_counter()
        out = self.generator.generate(SceneRequest(people, interaction, settings))
        timer = self.timers.setdefault(what, Timer())
        timer.seconds += time.perf_counter() - t0
        timer.clips += len(people)
        return [p.positions for p in out]


# --- the tables ------------------------------------------------------------------------------------------


class Column(NamedTuple):
    key: str
    header: str
    digits: int = 3


def cell(stat: Stat | None, digits: int = 3) -> str:
    if stat is None:
        return "–"
    if stat.n > 1:
        return f"{stat.mean:.{digits}f} ± {stat.ci:.{digits}f}"
    return f"{stat.mean:.{digits}f}"


def markdown_table(rows: dict[str, dict[str, Stat]], columns, first: str = "Method") -> str:
    """A markdown table: one row per entry of ``rows`` ({metric: Stat}), ``columns`` as
    Column(metric key, header, digits) or (key, header); a metric a row lacks is shown as '–'."""
    columns = [Column(*c) for c in columns]
    lines = [f"| {first} | " + " | ".join(c.header for c in columns) + " |", "|---|" + "---|" * len(columns)]
    for name, stats in rows.items():
        lines.append(f"| {name} | " + " | ".join(cell(stats.get(c.key), c.digits) for c in columns) + " |")
    return "\n".join(lines)
