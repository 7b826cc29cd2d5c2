"""What both reports (core.eval.paper and core.eval.control) share when they run: generation
through the product API (core.generate.Generator) with its time counted, replication seeds, the
generated joints as evaluator input, and the markdown tables the results are rendered into. Their
command lines share core.eval.command."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .. import motion
from ..motion import recanonicalize
from .results import Stat, Timer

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
    steps: int | None  # None: the product's default (or Quality's)
    guidance: float
    strength: float = 1.0
    eta: float | None = None  # None: the product's default (SamplerSettings)
    sampler: str | None = None  # None: the product's default
    quality: bool = False  # the paper's sampler (core.scene.SamplerSettings.quality) instead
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
        from ..scene import PersonSpec, SceneRequest

        paths = paths or [None] * len(texts)
        people = [PersonSpec(t, frames, path=p, seed=s) for t, p, s in zip(texts, paths, seeds, strict=True)]
        extra = {}
        if control is not None:
            extra.update(explicit_control=control[0], implicit_control=control[1])
            extra["control_strength"] = self.strength
        settings = self.settings(seeds[0], **extra)
        t0 = time.perf_counter()
        out = self.generator.generate(SceneRequest(people, interaction, settings))
        timer = self.timers.setdefault(what, Timer())
        timer.seconds += time.perf_counter() - t0
        timer.clips += len(people)
        return [p.positions for p in out]

    def settings(self, seed: int = 0, **extra):
        """The sampler settings every scene of the run gets (``extra`` on top)."""
        from ..scene import SamplerSettings

        chosen = {"guidance_scale": self.guidance, "seed": seed, **extra}
        for name in ("steps", "eta", "sampler"):
            if getattr(self, name) is not None:
                chosen[name] = getattr(self, name)
        return SamplerSettings.quality(**chosen) if self.quality else SamplerSettings(**chosen)

    def described(self) -> str:
        """The sampler in words, for a report: solver, steps, passes a step."""
        s = self.settings()
        one = self.generator.one_pass(s)
        passes = "one pass a step (distilled student)" if one else "guidance in two passes a step"
        return f"{s.described()}, η {s.eta:g}, {passes}"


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
