"""The typed results of the two reports (core.eval.paper, core.eval.control): what docs/results.json
and docs/control.json hold, field by field, and what the markdown reports are rendered from.

A field is added here once; :func:`to_json` writes every dataclass in declaration order (fields made
with :func:`optional` are left out while they are None), so the JSON files keep their layout.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, is_dataclass

from . import metrics


def optional():
    """A field that is left out of the JSON while it is None."""
    return field(default=None, metadata={"omit_none": True})


def to_json(obj):
    """Dataclasses (nested in dicts and lists too) as plain JSON values, fields in order."""
    if is_dataclass(obj):
        out = {}
        for f in fields(obj):
            value = getattr(obj, f.name)
            if value is None and f.metadata.get("omit_none"):
                continue
            out[f.name] = to_json(value)
        return out
    if isinstance(obj, dict):
        return {k: to_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_json(v) for v in obj]
    return obj


# --- shared ------------------------------------------------------------------------------------------


@dataclass
class Stat:
    """One metric over replications: mean, 95 % half-interval (1.96·std/√n) and n."""

    mean: float
    ci: float
    n: int


def aggregate(replications: list[dict[str, float]]) -> dict[str, Stat]:
    """{metric: Stat} over replications; a metric counts where it was measured."""
    keys = list(dict.fromkeys(k for r in replications for k in r))
    out = {}
    for k in keys:
        values = [r[k] for r in replications if k in r]
        mean, ci = metrics.confidence_interval(values)
        out[k] = Stat(mean, ci, len(values))
    return out


@dataclass
class Timer:
    """Generation time of one kind of scene, over its person-clips."""

    seconds: float = 0.0
    clips: int = 0

    def per_clip(self) -> float:
        return self.seconds / max(self.clips, 1)


@dataclass
class CheckpointInfo:
    path: str
    sha256: str
    stage: int | None
    steps: int | None
    control_branch: bool | None = optional()


@dataclass
class DataInfo:
    cache: str
    version: int | None


# --- the paper's metrics (docs/results.json) ----------------------------------------------------------


@dataclass
class EvaluatorInfo:
    path: str
    sha256: str
    steps: int | None


@dataclass
class PaperSettings:
    split: str
    steps: int
    guidance: float
    replications: int
    seeds: list[int]
    batch_sizes: list[int]
    max_clips: int | None
    mm_prompts: int
    mm_repeats: int
    mm_times: int
    three_scenes: int
    three_frames: int
    sampler: str = "DDIM"  # in words (core.eval.runner.Runner.described)


@dataclass
class Replication:
    """One replication of the paper's sets: metrics per row and the size of each set."""

    rows: dict[str, dict[str, float]]
    counts: dict[str, int]


@dataclass
class PaperResult:
    date: str
    command: str
    wall_seconds: float
    git_commit: str
    checkpoint: CheckpointInfo
    evaluator: EvaluatorInfo
    data: DataInfo
    settings: PaperSettings
    counts: dict[str, int]
    counts_text: str
    timing: dict[str, Timer]
    timing_text: str
    notes: str
    ablation_note: str
    aggregate: dict[str, dict[str, Stat]]
    replications: list[dict[str, dict[str, float]]]
    evaluator_accuracy: dict | None
    evaluator_accuracy_text: str

    def to_json(self) -> dict:
        return to_json(self)


# --- path following (docs/control.json) ----------------------------------------------------------------


@dataclass
class ControlEvaluatorInfo:
    text: str
    reference: int | None
    path: str | None = optional()
    sha256: str | None = optional()
    steps: int | None = optional()


@dataclass
class ControlSettings:
    split: str
    clips: int
    available: int
    skipped_short: int
    mean_frames: float
    steps: int
    sampler: str  # in words (core.eval.runner.Runner.described)
    guidance: float
    strength: float
    seeds: int
    seed: int
    seed_list: list[int]
    batch_size: int
    batch_size_used: int
    settings: list[str]
    waypoints: int
    thresholds_m: list[float]


@dataclass
class ClipInfo:
    key: str
    frames: int
    text: str


@dataclass
class ClipError:
    """One clip's pelvis error and foot skating under one variant, setting and seed."""

    variant: str
    setting: str
    clip: str
    frames: int
    pelvis_cm: float
    max_cm: float
    foot_skating: float
    seed: int | None = optional()


@dataclass
class Goal:
    """The goal on one variant: mean pelvis error and foot-skating change of ``setting``."""

    setting: str
    pelvis_cm: float | None = optional()
    pelvis_cm_ci: float | None = optional()
    pelvis_ok: bool | None = optional()
    skating_delta: float | None = optional()
    skating_delta_ci: float | None = optional()
    skating_ok: bool | None = optional()
    met: bool = False
    why: str | None = optional()


@dataclass
class PairResult:
    key: str
    real: bool
    frames: int
    texts: list[str]
    interaction: str
    aggregate: dict[str, dict[str, Stat]]
    replications: list[dict[str, dict[str, float]]]
    person1_identical: bool
    person2_changed: bool
    identity_text: str


@dataclass
class GenerationTime:
    seconds: float
    person_clips: int


@dataclass
class ControlResult:
    date: str
    command: str
    checkpoint: CheckpointInfo
    evaluator: ControlEvaluatorInfo
    settings: ControlSettings
    clips: list[ClipInfo]
    aggregate: dict[str, dict]
    replications: list[dict[str, dict[str, dict[str, float]]]]
    per_clip: list[ClipError]
    goal: dict[str, Goal]
    goal_setting: str
    branch_note: str
    pair: PairResult | None = None
    timing: dict[str, GenerationTime] = field(default_factory=dict)
    timing_text: str = ""
    wall_seconds: float = 0.0
    git_commit: str | None = optional()
    data: DataInfo | None = optional()

    def to_json(self) -> dict:
        return to_json(self)
