"""The model's training loop, run by ``python -m core.tools.train``: stage 1 (generation module),
stage 2 (interaction module) or stage 3 (the spatial control branch, on single people with random
joint hints; everything else frozen); with ``--distill-guidance`` a student of a stage-2 model that
predicts its guided output in one pass (core.model.distill), on single people and pairs in turn.

A plain loop: sample a batch, embed its texts (cached), one AdamW step, an EMA of the weights.
Every few minutes it writes ``last.safetensors`` (EMA weights, loadable by generation) and
``last.train.safetensors`` + ``.json`` (raw weights, optimiser moments, step, RNG) so that
``--resume`` continues where it stopped. A progress line goes to stdout and ``train.log``.
Multi-GPU: ``torchrun --nproc_per_node N -m core.tools.train …`` runs one process a GPU (torch.distributed,
gradients all-reduced every step; each rank samples its own batches).
"""

from __future__ import annotations

import argparse
import copy
import os
import time
from pathlib import Path

import numpy as np
import torch

from . import text as text_module
from . import training_state
from .data.cache import Cache
from .data.dataset import PairMotionDataset, SingleMotionDataset, collate
from .data.hints import HintMotionDataset
from .model.checkpoint import load_checkpoint, save_checkpoint
from .model.config import ModelConfig
from .model.distill import guidance_distillation_loss
from .model.freemotion import FreeMotion
from .model.precision import native_bfloat16
from .provenance import git_commit

REPO = Path(__file__).resolve().parents[1]


def _relative(path: Path) -> str:
    """A path as a checkpoint records it: relative to the repository where it lies inside it, so
    no machine's folders end up in committed weights."""
    path = Path(path).resolve()
    return str(path.relative_to(REPO)) if path.is_relative_to(REPO) else path.name


def draw_batch(data, rng: np.random.Generator, args, normalizer) -> dict:
    """A collated batch of ``args.batch_size`` crops from ``data``, texts still strings."""
    # One crop length per batch, uniform over [min_frames, max_frames]: short batches are cheap
    # on a CPU and every position up to the longest crop still gets trained.
    data.max_frames = int(rng.integers(args.min_frames, args.max_frames + 1))
    weights = getattr(data, "weights", None)
    idx = rng.choice(len(data), args.batch_size, p=weights)
    return collate([data[int(i)] for i in idx], normalizer)


class _Batches(torch.utils.data.IterableDataset):
    """Endless batches for a DataLoader worker, seeded by the worker and the step it starts at."""

    def __init__(self, data, args, normalizer, step: int):
        self.data, self.args, self.normalizer, self.step = data, args, normalizer, step

    def __iter__(self):
        info = torch.utils.data.get_worker_info()
        worker = info.id if info is not None else 0
        rng = np.random.default_rng((self.args.seed, self.step, worker))
        self.data.rng = np.random.default_rng((self.args.seed, self.step, worker, 1))
        while True:
            yield draw_batch(self.data, rng, self.args, self.normalizer)


class Trainer:
    def __init__(self, args):
        self.args = args
        self.distributed = int(os.environ.get("WORLD_SIZE", "1")) > 1
        if self.distributed:
            torch.distributed.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
            self.rank = torch.distributed.get_rank()
            local = int(os.environ.get("LOCAL_RANK", 0))
            self.device = torch.device(f"cuda:{local}" if torch.cuda.is_available() else "cpu")
            if self.device.type == "cuda":
                torch.cuda.set_device(self.device)
        else:
            self.rank = 0
            self.device = torch.device(args.device or ("cuda" if torch.cuda.is_available() else "cpu"))
        torch.manual_seed(args.seed + self.rank)
        self.out = Path(args.out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.cache = Cache.load(args.cache)
        self.normalizer = self.cache.normalizer
        # A table of pre-computed caption vectors stands in for the encoder where its weights
        # cannot travel (core.tools.data pack writes one).
        self.encoder = (
            text_module.EmbeddingTable.load(args.texts) if args.texts else text_module.get_encoder()
        )
        data_seed = args.seed * 1000 + self.rank
        if args.stage in (1, 3):
            single = SingleMotionDataset if args.stage == 1 else HintMotionDataset
            self.data = single(
                self.cache, "train", seed=data_seed, balance=args.balance, from_start=args.from_start
            )
        else:
            self.data = PairMotionDataset(
                self.cache, "train", seed=data_seed, real_fraction=args.real_fraction
            )
        # Distillation alternates single people (the generation module alone) with pairs.
        self.singles = (
            SingleMotionDataset(self.cache, "train", seed=data_seed + 1, balance=args.balance)
            if args.distill_guidance
            else None
        )
        self.stage = "distill" if args.distill_guidance else args.stage
        self.rng = np.random.default_rng(data_seed)
        self.model, self.step = self._build_model(), 0
        self.ema = copy.deepcopy(self.model).eval()
        self.ema.requires_grad_(False)
        self.params = self.model.stage_parameters(self.stage)
        if args.hold:  # modules that keep their values: e.g. an attention whose logits run away
            held = {id(p) for n, p in self.model.named_parameters() if n.startswith(tuple(args.hold))}
            if not held:
                raise SystemExit(f"--hold {' '.join(args.hold)}: no parameter of the model is under them")
            for p in self.params:
                if id(p) in held:
                    p.requires_grad_(False)
            self.params = [p for p in self.params if id(p) not in held]
        # Only what trains changes; the EMA of frozen modules is their own value already.
        trainable = {id(p) for p in self.params}
        pairs = [
            (e, p)
            for e, p in zip(self.ema.parameters(), self.model.parameters(), strict=True)
            if id(p) in trainable
        ]
        self.ema_params, self.model_params = [e for e, _ in pairs], [p for _, p in pairs]
        # One fused kernel for all parameters instead of a loop of small ones per tensor.
        self.optim = torch.optim.AdamW(self.params, lr=args.lr, weight_decay=args.weight_decay, fused=True)
        if args.resume and self._state_path().with_suffix(".json").exists():
            self._load_state()
        if self.distributed:  # data parallel: same start on every rank, gradients averaged each step
            for t in self.model.state_dict().values():
                torch.distributed.broadcast(t, 0)
            self.ema.load_state_dict(self.model.state_dict())
        self.log_path = self.out / "train.log"
        self.loader = self._start_loader()
        # Every caption once, up front (a few thousand strings, seconds): later batches only look
        # them up instead of running the text encoder on each new string mid-training.
        self.encoder.encode(self.data.all_texts() + (self.singles.all_texts() if self.singles else []))

    def _build_model(self) -> FreeMotion:
        a = self.args
        if a.distill_guidance:
            if a.stage != 2 or not a.init:
                raise SystemExit("--distill-guidance needs --stage 2 and --init <stage-2 checkpoint>")
            model = load_checkpoint(a.init).model.without_control_branch()
            self.teacher = copy.deepcopy(model).to(self.device).eval().requires_grad_(False)
            model.set_stage("distill")
            return model.to(self.device).train()
        if a.stage == 2:
            if not a.init:
                raise SystemExit("stage 2 needs --init <stage-1 checkpoint>")
            model = load_checkpoint(a.init).model.without_control_branch()
            if not a.keep_interaction:  # a fresh ControlNet copy of the trained generation module
                model.init_interaction_from_generation()
        elif a.stage == 3:
            if not a.init:
                raise SystemExit("stage 3 needs --init <stage-2 checkpoint>")
            # A fresh branch copied from the generation module; a checkpoint that has one keeps it.
            model = load_checkpoint(a.init).model.with_control_branch()
            if a.hint_weight is not None:
                model.config.loss_weights["hint"] = a.hint_weight
        elif a.init:  # stage 1 continued from a checkpoint (its architecture, its weights)
            model = load_checkpoint(a.init).model.without_control_branch()
        else:
            overrides = {
                "latent_dim": a.latent_dim,
                "num_layers": a.layers,
                "num_heads": a.heads,
                "ff_size": a.ff,
                "frames_per_token": a.frames_per_token,
            }
            config = getattr(ModelConfig, a.size)(**{k: v for k, v in overrides.items() if v})
            model = FreeMotion(config)
        if a.contact_weight is not None:
            model.config.loss_weights["contact"] = a.contact_weight
        if a.dropout is not None:
            model.set_dropout(a.dropout)
        model.set_stage(a.stage)
        return model.to(self.device).train()

    # --- checkpoints ---------------------------------------------------------------------------

    def _state_path(self) -> Path:
        return self.out / "last.train.safetensors"

    def _save(self) -> None:
        if self.rank:
            return
        meta = {
            "stage": self.args.stage,
            "steps": self.step,
            "batch_size": self.args.batch_size,
            "git_commit": git_commit(),
            "data": {"cache": _relative(self.args.cache), "licences": self.cache.manifest.licences},
            "data_statistics": self.cache.manifest.statistics,
            "train_seconds": round(self.elapsed, 1),
            "init": str(self.args.init) if self.args.init else None,
            "own_text": bool(self.args.stage == 2 and self.args.own_text),
        }
        if self.args.distill_guidance:  # the guidance it folds in; core.generate samples it in one pass
            meta["guidance_distilled"] = {
                "scale": self.args.guidance_scale,
                "smoothing": self.args.guidance_smoothing,
                "teacher": str(self.args.init),
            }
        save_checkpoint(self.out / "last", self.ema, self.normalizer, self.encoder.model_id, meta)
        tensors = training_state.model_tensors(self.model)
        tensors.update(training_state.adam_tensors(self.optim, self.params))
        # Every random stream a step draws from (batches; crops, captions and mirroring; diffusion
        # steps, noise and dropout), so a resumed run goes on as if it had not stopped.
        tensors["torch_rng"] = torch.get_rng_state()
        if self.device.type == "cuda":
            tensors["cuda_rng"] = torch.cuda.get_rng_state(self.device)
        state = {
            "step": self.step,
            "elapsed": self.elapsed,
            "rng": self.rng.bit_generator.state,
            "data_rng": self.data.rng.bit_generator.state,
            **meta,
        }
        training_state.save_state(self._state_path(), tensors, state)

    def _load_state(self) -> None:
        tensors, state = training_state.load_state(self._state_path())
        self.model.load_state_dict(training_state.model_state(tensors))
        self.ema.load_state_dict(load_checkpoint(self.out / "last").model.state_dict())
        self.ema.to(self.device)
        training_state.restore_adam(self.optim, self.params, tensors, state["step"], device=self.device)
        self.step, self.resumed_elapsed = state["step"], state["elapsed"]
        self.rng.bit_generator.state = state["rng"]
        # States saved before these were kept, and the other processes of a multi-GPU run (only
        # the first one saves), restart these streams.
        if "data_rng" in state and not self.distributed:
            self.data.rng.bit_generator.state = state["data_rng"]
            torch.set_rng_state(tensors["torch_rng"])
            if "cuda_rng" in tensors and self.device.type == "cuda":
                torch.cuda.set_rng_state(tensors["cuda_rng"], self.device)
        print(f"resumed from step {self.step}", flush=True)

    # --- the loop ------------------------------------------------------------------------------

    def batch(self) -> dict:
        if self.loader is None:
            return self.with_text(self.samples())
        return self.with_text(next(self.loader))

    def samples(self) -> dict:
        """A collated batch of crops, texts still strings."""
        data = self.singles if self.singles is not None and self.step % 2 == 0 else self.data
        return draw_batch(data, self.rng, self.args, self.normalizer)

    def _start_loader(self):
        """Batches drawn by ``--loader-workers`` processes ahead of the step (a GPU outruns one
        Python process assembling crops); each worker draws with its own seed."""
        if not self.args.loader_workers:
            return None
        if self.singles is not None:  # the workers would draw pairs only
            raise SystemExit("--distill-guidance draws its batches in the loop: leave --loader-workers at 0")
        loader = torch.utils.data.DataLoader(
            _Batches(self.data, self.args, self.normalizer, self.step),
            batch_size=None,
            num_workers=self.args.loader_workers,
            prefetch_factor=4,
            persistent_workers=True,
        )
        return iter(loader)

    def with_text(self, b: dict) -> dict:
        """The batch on the device with its texts embedded into one conditioning vector a sample."""
        text = text_module.embed(self.encoder, b.pop("texts"), self.device)
        inter = text_module.embed(self.encoder, b.pop("interactions"), self.device)
        b = {k: v.to(self.device) for k, v in b.items()}
        b["text"] = FreeMotion.text_vector(text, inter)
        # The generation module reads the person's own text (as core.scene.SamplerSettings.
        # own_text_to_generation samples it); a student learns its teacher the same way.
        if self.args.stage == 2 and self.args.own_text:
            b["individual"] = text
        return b

    @property
    def amp(self) -> bool:
        a = self.args
        return a.amp == "bf16" or (a.amp == "auto" and native_bfloat16(self.device))

    def train_step(self, batch: dict, lap=lambda name: None) -> tuple[torch.Tensor, dict]:
        """One optimiser step on ``batch``; ``lap(name)`` is called after each phase (the bench's
        profile)."""
        a = self.args
        time_share = getattr(self, "elapsed", 0.0) / (a.minutes * 60) if a.minutes else 0.0
        for g in self.optim.param_groups:
            g["lr"] = training_state.lr_at(self.step, a.steps, a.lr, a.warmup, time_share, a.schedule)
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.amp):
            if a.distill_guidance:
                scale, smoothing = a.guidance_scale, a.guidance_smoothing
                loss, terms = guidance_distillation_loss(
                    self.model, self.teacher, self.model.schedule, batch, scale, smoothing
                )
            else:
                loss, terms = self.model.training_loss(batch, a.stage, self.normalizer)
        lap("losses")
        self.optim.zero_grad(set_to_none=True)
        loss.backward()
        lap("backward")
        if self.distributed:
            for p in self.params:
                if p.grad is not None:
                    torch.distributed.all_reduce(p.grad)
                    p.grad /= torch.distributed.get_world_size()
        torch.nn.utils.clip_grad_norm_(self.params, a.clip)
        self.optim.step()
        lap("optimiser")
        self._update_ema()
        lap("EMA")
        self.step += 1
        return loss, terms

    @torch.no_grad()
    def _update_ema(self) -> None:
        decay = min(self.args.ema, (1 + self.step) / (10 + self.step))
        torch._foreach_lerp_(self.ema_params, self.model_params, 1 - decay)

    def close(self) -> None:
        """Leave the process group together: a process that exits with the group's threads still
        running is aborted by the C++ runtime (``terminate called without an active exception``)."""
        if self.distributed and torch.distributed.is_initialized():
            torch.distributed.barrier()  # the last to finish (the saver) is waited for
            torch.distributed.destroy_process_group()

    def run(self) -> None:
        """Train to ``--steps`` or ``--minutes``, saving every ``--save-minutes``. A run whose loss
        diverges stops without saving (raises :class:`Diverged`): the last state saved before
        it is what ``--resume`` continues from."""
        a = self.args
        start = time.time() - getattr(self, "resumed_elapsed", 0.0)
        last_save, window, t_window = time.time(), [], time.time()
        watch = training_state.LossWatch()
        while self.step < a.steps:
            self.elapsed = time.time() - start
            if a.minutes and self.elapsed > a.minutes * 60:
                break
            loss, terms = self.train_step(self.batch())
            window.append({"loss": float(loss.detach()), **{k: float(v) for k, v in terms.items()}})
            if self.step % a.log_every == 0:
                mean = {k: np.mean([w[k] for w in window]) for k in window[0]}
                watch.add(self._everyones(mean["loss"]))
                if self.rank == 0:
                    self._log(mean, len(window) / (time.time() - t_window))
                window, t_window = [], time.time()
                if watch.diverged():
                    ref = watch.reference()
                    before = f" against {ref:.4g} before" if ref is not None else ""
                    raise Diverged(
                        f"stage {a.stage} diverged at step {self.step} (loss {watch.means[-1]:.4g}"
                        f"{before}); nothing saved since. --resume continues from the last saved "
                        "state; a lower --lr may be needed"
                    )
            # Saved only once the loss has a history to be judged against (a few windows after a
            # resume) and is not rising away from it.
            due = time.time() - last_save > a.save_minutes * 60
            if due and watch.reference() is not None and watch.settled():
                self._save()
                last_save = time.time()
        self.elapsed = time.time() - start
        if not watch.settled():
            raise Diverged(f"stage {a.stage} ended with its loss still rising; the last saved state is kept")
        self._save()
        if self.rank == 0:
            print(f"saved {self.out / 'last.safetensors'} at step {self.step}", flush=True)

    def _everyones(self, value: float) -> float:
        """``value`` averaged over the processes of a multi-GPU run, so they all stop together."""
        if not self.distributed:
            return float(value)
        t = torch.tensor([float(value)], dtype=torch.float64, device=self.device)
        torch.distributed.all_reduce(t)
        return float(t) / torch.distributed.get_world_size()

    def _log(self, mean: dict, rate: float) -> None:
        a = self.args
        line = (
            f"stage {a.stage} step {self.step}/{a.steps} loss {mean['loss']:.4f} "
            + " ".join(f"{k} {v:.4f}" for k, v in mean.items() if k != "loss")
            + f" | {rate:.2f} steps/s lr {self.optim.param_groups[0]['lr']:.2e} "
            f"elapsed {self.elapsed / 60:.1f} min"
        )
        print(line, flush=True)
        with open(self.log_path, "a") as log:
            log.write(line + "\n")


class Diverged(RuntimeError):
    """The training loss ran away; the run stopped without saving over its last good state."""


def parse_args(argv=None):
    """The command line of ``python -m core.tools.train``."""
    p = argparse.ArgumentParser(prog="python -m core.tools.train", description=__doc__)
    p.add_argument("--stage", type=int, choices=(1, 2, 3), required=True)
    p.add_argument("--cache", type=Path, default=REPO / "cache" / "dataset")
    p.add_argument("--out", type=Path, required=True, help="run folder (checkpoints, train.log)")
    p.add_argument(
        "--init",
        type=Path,
        help="stage 2: the stage-1 checkpoint to start from; stage 3: the stage-2 one; "
        "stage 1: a checkpoint whose generation module trains on",
    )
    p.add_argument(
        "--keep-interaction",
        action="store_true",
        help="stage 2: continue the interaction module of a stage-2 --init instead of copying it afresh",
    )
    p.add_argument("--size", choices=("small", "paper"), default="small")
    p.add_argument("--latent-dim", type=int)
    p.add_argument("--layers", type=int)
    p.add_argument("--heads", type=int)
    p.add_argument("--ff", type=int)
    p.add_argument("--frames-per-token", type=int, help="token layout (config default: 1 frame a token)")
    p.add_argument("--steps", type=int, default=20000)
    p.add_argument(
        "--minutes", type=float, default=0.0, help="stop after this much training time (0 = no limit)"
    )
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--min-frames", type=int, default=40, help="shortest crop of a batch")
    p.add_argument("--max-frames", type=int, default=299, help="longest crop of a batch (feature frames)")
    p.add_argument(
        "--balance",
        type=float,
        default=0.5,
        help="stages 1 and 3: draw an action with n clips in proportion to n^(1 - balance) (0 = uniform)",
    )
    p.add_argument(
        "--schedule",
        choices=("cosine", "constant"),
        default="cosine",
        help="learning rate after the warm-up: a cosine to zero over --steps or --minutes, or held",
    )
    p.add_argument(
        "--from-start",
        type=float,
        default=0.0,
        help="stages 1 and 3: share of crops that start at the clip's first frame, where its action begins",
    )
    p.add_argument("--lr", type=float, default=2e-4)
    p.add_argument("--weight-decay", type=float, default=2e-5)
    p.add_argument("--warmup", type=int, default=500)
    p.add_argument("--clip", type=float, default=0.5)
    p.add_argument(
        "--hold",
        nargs="+",
        metavar="MODULE",
        help="parameters under these names keep their values: a run continued from the default holds "
        "generation.blocks.3.condition_sa_block (its attention logits grow until a held-rate run diverges) "
        "and generation.out (trained in float32 it costs the samples their spread): docs/TRAINING.md",
    )
    p.add_argument("--ema", type=float, default=0.999)
    p.add_argument(
        "--dropout", type=float, help="every dropout's rate (default: the checkpoint's or config's)"
    )
    p.add_argument(
        "--own-text",
        action="store_true",
        help="stage 2: the generation module reads each person's own caption, the interaction module "
        "own + interaction (as core.generate samples by default; reference 7.4)",
    )
    p.add_argument(
        "--distill-guidance",
        action="store_true",
        help="train a student of the --init stage-2 model that gives its guided prediction in one pass",
    )
    p.add_argument(
        "--guidance-scale", type=float, default=3.5, help="--distill-guidance: the scale folded in"
    )
    p.add_argument(
        "--guidance-smoothing", type=float, default=3.0, help="--distill-guidance: its smoothing (frames)"
    )
    p.add_argument(
        "--real-fraction", type=float, default=0.5, help="stage 2: share of real (vs synthetic) pairs"
    )
    p.add_argument(
        "--contact-weight",
        type=float,
        help="weight of the planted-foot loss (foot speed where the data's foot is down; default 0)",
    )
    p.add_argument(
        "--hint-weight",
        type=float,
        help="stage 3: weight of the loss on the hinted coordinates (config's default: 0)",
    )
    p.add_argument("--save-minutes", type=float, default=3.0)
    p.add_argument("--log-every", type=int, default=25)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device")
    p.add_argument(
        "--loader-workers", type=int, default=0, help="processes drawing batches ahead (0: in the loop)"
    )
    p.add_argument("--texts", type=Path, help="caption vectors (core.tools.data pack) instead of the encoder")
    p.add_argument("--threads", type=int, default=0, help="CPU threads for torch (0 = torch's default)")
    p.add_argument("--resume", action="store_true", help="continue from the run folder's last state")
    p.add_argument(
        "--amp",
        choices=("auto", "bf16", "off"),
        default="auto",
        help="bfloat16 autocast (weights and optimiser stay float32); auto: where the device has it natively",
    )
    return p.parse_args(argv)
