"""The evaluator's training loop: both variants in alternation on the train split, within a
wall-clock budget, saved every few minutes with the state ``--resume`` continues from
(core.training_state, the format the model's trainer writes too). The command is
``python -m core.tools.evaluator train``."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from .. import training_state
from ..provenance import git_commit
from .accuracy import format_accuracy, held_out_accuracy
from .network import (
    PERSONS,
    VARIANTS,
    Evaluator,
    EvaluatorConfig,
    Evaluators,
    contrastive_loss,
    pad_motions,
    positives,
    save_evaluators,
    text_vectors,
    weight_paths,
)
from .samples import Sample, SampleSource


class EvaluatorTrainer:
    """Trains both variants in alternation on the train split, within a wall-clock budget."""

    def __init__(self, cache, args, encoder=None, configs: dict[str, EvaluatorConfig] | None = None):
        self.args, self.cache = args, cache
        self.encoder = encoder
        torch.manual_seed(args.seed)
        mean, std = cache.normalizer.mean, cache.normalizer.std
        configs = configs or {v: EvaluatorConfig(persons=PERSONS[v]) for v in VARIANTS}
        self.models = {v: Evaluator(configs[v], mean, std).train() for v in VARIANTS}
        self.sources = {
            v: SampleSource(cache, "train", PERSONS[v], seed=args.seed * 10 + i, mirror=True)
            for i, v in enumerate(VARIANTS)
        }
        self.optims = {
            v: torch.optim.AdamW(m.parameters(), lr=args.lr, weight_decay=args.weight_decay)
            for v, m in self.models.items()
        }
        self.queues: dict[str, list] = {v: [] for v in VARIANTS}
        self.step, self.elapsed = 0, 0.0
        self.out = Path(args.out)
        self.work = Path(args.work)

    # --- state -----------------------------------------------------------------------------------

    def _state_path(self) -> Path:
        return self.work / "evaluator.train.safetensors"

    def save(self, accuracy: dict | None = None) -> None:
        meta = {
            "steps": self.step,
            "batch_size": self.args.batch_size,
            "train_seconds": round(self.elapsed, 1),
            "git_commit": git_commit(),
            "trained_on": "train split only",
            "data": {
                "cache": str(self.args.cache),
                "cache_version": self.cache.manifest.version,
                "licences": self.cache.manifest.licences or [],
                "statistics": self.cache.manifest.statistics or {},
                "train_items": {v: len(s) for v, s in self.sources.items()},
            },
        }
        if accuracy is not None:
            meta["held_out_accuracy"] = accuracy
        save_evaluators(self.out, Evaluators(self.models["single"], self.models["pair"], metadata=meta))
        self.work.mkdir(parents=True, exist_ok=True)
        tensors = {}
        for v, opt in self.optims.items():
            tensors.update(training_state.adam_tensors(opt, self.models[v].parameters(), f"{v}."))
            tensors.update(training_state.model_tensors(self.models[v], f"{v}."))
        rngs = {v: s.rng.bit_generator.state for v, s in self.sources.items()}
        state = {"step": self.step, "elapsed": self.elapsed, "rng": rngs, "args": vars(self.args)}
        training_state.save_state(self._state_path(), tensors, state)

    def resume(self) -> bool:
        saved = training_state.load_state(self._state_path())
        if saved is None:
            return False
        tensors, state = saved
        for v, model in self.models.items():
            model.load_state_dict(training_state.model_state(tensors, f"{v}."))
            training_state.restore_adam(self.optims[v], model.parameters(), tensors, state["step"], f"{v}.")
            self.sources[v].rng.bit_generator.state = state["rng"][v]
        self.step, self.elapsed = int(state["step"]), float(state["elapsed"])
        return True

    # --- the loop --------------------------------------------------------------------------------

    def next_batch(self, variant: str) -> list[Sample]:
        if not self.queues[variant]:
            self.queues[variant] = self.sources[variant].batch(self.args.batch_size)
        return self.queues[variant].pop()

    def train_step(self, variant: str) -> tuple[float, float]:
        """One optimiser step of one variant: (loss, in-batch top-1 motion->text accuracy)."""
        model, opt = self.models[variant], self.optims[variant]
        batch = self.next_batch(variant)
        x, mask = pad_motions([s.motion for s in batch], model.config.persons)
        texts = [s.text for s in batch]
        pos = positives([s.captions for s in batch], texts)
        m = model.encode_motion(x, mask)
        t = model.encode_text(text_vectors(texts, self.encoder))
        loss = contrastive_loss(m, t, pos)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        with torch.no_grad():
            acc = pos[torch.arange(len(batch)), (m @ t.T).argmax(1)].float().mean()
        return float(loss.detach()), float(acc)

    def run(self, log=print) -> None:
        a = self.args
        start = time.time() - self.elapsed
        session_start, last_save = time.time(), time.time()
        window = {v: [] for v in VARIANTS}
        t_window, n_window = time.time(), 0
        while self.step < a.steps and (not a.minutes or time.time() - session_start < a.minutes * 60):
            lr = training_state.lr_at(self.step, a.steps, a.lr, a.warmup)
            for opt in self.optims.values():
                for g in opt.param_groups:
                    g["lr"] = lr
            for v in VARIANTS:
                window[v].append(self.train_step(v))
            self.step += 1
            n_window += 1
            self.elapsed = time.time() - start
            if self.step % a.log_every == 0:
                parts = []
                for v in VARIANTS:
                    loss, acc = np.mean(window[v], axis=0)
                    parts.append(f"{v} loss {loss:.3f} top1@{a.batch_size} {acc:.2f}")
                    window[v] = []
                rate = n_window / max(time.time() - t_window, 1e-6)
                scale = float(self.models["single"].logit_scale.detach())
                log(
                    f"evaluator step {self.step}/{a.steps} "
                    + " | ".join(parts)
                    + f" | scale {scale:.1f} lr {lr:.1e} {rate:.2f} steps/s"
                    + f" elapsed {self.elapsed / 60:.1f} min"
                )
                t_window, n_window = time.time(), 0
            if time.time() - last_save > a.save_minutes * 60:
                self.save()
                last_save = time.time()
        self.elapsed = time.time() - start
        for m in self.models.values():
            m.eval()
        accuracy = {
            "val": held_out_accuracy(self.evaluators(), self.cache, "val", draws=a.accuracy_draws, seed=1),
            "test": held_out_accuracy(self.evaluators(), self.cache, "test", draws=a.accuracy_draws, seed=2),
        }
        self.save(accuracy)
        for m in self.models.values():
            m.train()
        log(f"saved {weight_paths(self.out)[0]} at step {self.step}")
        log(format_accuracy(accuracy))

    def evaluators(self) -> Evaluators:
        return Evaluators(self.models["single"], self.models["pair"])
