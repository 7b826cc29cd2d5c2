"""What both trainers (the model's, core.tools.train, and the evaluator's, core.eval.training) share:
the learning-rate schedule and the state ``--resume`` continues from.

A run's state is one ``.safetensors`` file (raw weights under ``<prefix>model.``, AdamW moments
under ``<prefix>optim.<i>.exp_avg`` / ``exp_avg_sq``) and a ``.json`` beside it (step, elapsed
time, RNG states and whatever else the trainer records).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

MOMENTS = ("exp_avg", "exp_avg_sq")


def lr_at(
    step: int, total: int, base: float, warmup: int, time_share: float = 0.0, schedule: str = "cosine"
) -> float:
    """Linear warm-up, then a cosine to zero over the steps or over the time budget (``time_share``:
    the share of it spent), whichever runs out first: a run capped by minutes still anneals, on
    any machine, whatever its speed. ``schedule="constant"`` holds ``base`` after the warm-up:
    in every stage-1 run that trained its output layer the samples lost diversity and FID doubled
    once a cosine went below about half its rate (with that layer held they did not:
    docs/TRAINING.md), and the EMA of the weights does the averaging."""
    if step < warmup:
        return base * (step + 1) / warmup
    if schedule == "constant":
        return base
    progress = max((step - warmup) / max(1, total - warmup), time_share)
    return base * 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))


class LossWatch:
    """The means of the last few logging windows of the training loss, to tell a run that has
    diverged from one that is noisy. A stage-1 run held at 4.5e-5 went from a window mean of 0.075
    to 0.43 within 250 steps and to 900 within 1,000, and its next saves replaced the last good
    state; window means of a healthy run vary by about ±20 %."""

    def __init__(self, history: int = 20, diverged: float = 3.0, unsettled: float = 1.5):
        self.history, self.diverged_at, self.unsettled_at = history, diverged, unsettled
        self.means: list[float] = []

    def add(self, mean: float) -> None:
        self.means = [*self.means, float(mean)][-(self.history + 2) :]

    def reference(self) -> float | None:
        """The median of the windows before the last two (None until there are four)."""
        earlier = self.means[:-2][-self.history :]
        return float(sorted(earlier)[len(earlier) // 2]) if len(earlier) >= 4 else None

    def diverged(self) -> bool:
        """A window that is not finite, or the last two over ``diverged`` × the median before."""
        if self.means and not math.isfinite(self.means[-1]):
            return True
        ref = self.reference()
        return ref is not None and min(self.means[-2:]) > self.diverged_at * ref

    def settled(self) -> bool:
        """Whether a state saved now is a good one to keep: the last window finite and within
        ``unsettled`` × the median of the windows before it."""
        if not self.means:
            return True
        ref = self.reference()
        last = self.means[-1]
        return math.isfinite(last) and (ref is None or last <= self.unsettled_at * ref)


def model_tensors(model: torch.nn.Module, prefix: str = "") -> dict[str, torch.Tensor]:
    """The raw weights of ``model`` under ``<prefix>model.``."""
    return {f"{prefix}model.{k}": t.detach().cpu().contiguous() for k, t in model.state_dict().items()}


def model_state(tensors: dict[str, torch.Tensor], prefix: str = "") -> dict[str, torch.Tensor]:
    """The state dict stored by :func:`model_tensors` under ``prefix``."""
    head = f"{prefix}model."
    return {k[len(head) :]: t for k, t in tensors.items() if k.startswith(head)}


def adam_tensors(optim: torch.optim.Optimizer, params, prefix: str = "") -> dict[str, torch.Tensor]:
    """The AdamW moments of ``params`` (in order) under ``<prefix>optim.<i>.``."""
    out = {}
    for i, p in enumerate(params):
        st = optim.state.get(p, {})
        for key in MOMENTS:
            if key in st:
                out[f"{prefix}optim.{i}.{key}"] = st[key].detach().cpu().contiguous()
    return out


def restore_adam(optim, params, tensors: dict[str, torch.Tensor], step: int, prefix: str = "", device=None):
    """Put the moments stored by :func:`adam_tensors` back, with AdamW's step count at ``step``."""
    for i, p in enumerate(params):
        if f"{prefix}optim.{i}.exp_avg" in tensors:
            optim.state[p] = {
                "step": torch.tensor(float(step)),
                **{key: _on(tensors[f"{prefix}optim.{i}.{key}"], device) for key in MOMENTS},
            }


def _on(t: torch.Tensor, device) -> torch.Tensor:
    return t if device is None else t.to(device)


def save_state(path: Path, tensors: dict[str, torch.Tensor], state: dict) -> None:
    """Write the tensors to ``path`` (through a temporary file, so a killed run leaves the last
    complete one) and ``state`` to the ``.json`` beside it."""
    path = Path(path)
    tmp = path.with_suffix(".tmp")
    save_file(tensors, str(tmp))
    tmp.rename(path)
    path.with_suffix(".json").write_text(json.dumps(state, default=str))


def load_state(path: Path) -> tuple[dict[str, torch.Tensor], dict] | None:
    """(tensors, state) saved by :func:`save_state`; None where no state was saved."""
    path = Path(path)
    if not path.with_suffix(".json").exists():
        return None
    return load_file(str(path)), json.loads(path.with_suffix(".json").read_text())


@torch.no_grad()
def attention_logits(denoiser, frames: int = 120, seed: int = 0) -> dict[str, float]:
    """The largest |q·k|/√d of each attention of ``denoiser`` (a generation module) on unit noise
    at four diffusion steps: the logits that grow while a run holds its rate, until its loss runs
    away (docs/TRAINING.md, "The runaway's cause"; values in the thousands make that attention a
    hard argmax)."""
    from .model.blocks import MultiHeadAttention

    largest: dict[str, float] = {}

    def record(name):
        def hook(module, args):
            largest[name] = max(largest.get(name, 0.0), float(module.logits(args[0]).abs().amax()))

        return hook

    hooks = [
        m.register_forward_pre_hook(record(name))
        for name, m in denoiser.named_modules()
        if isinstance(m, MultiHeadAttention)
    ]
    was_training = denoiser.training
    denoiser.eval()  # no dropout: the same weights give the same figures
    try:
        g = torch.Generator().manual_seed(seed)
        x = torch.randn(
            4, frames, denoiser.motion_embed.in_features // denoiser.frames_per_token, generator=g
        )
        t = torch.tensor([50, 300, 600, 900])
        text = torch.zeros(4, denoiser.text_embed.in_features)
        denoiser(x, t, text, torch.ones(4, frames, dtype=torch.bool))
    finally:
        denoiser.train(was_training)
        for h in hooks:
            h.remove()
    return {name.removesuffix(".attention"): round(v, 1) for name, v in largest.items()}
