"""``python -m core.tools.bench --train``: training throughput, today's trainer against the code path the
committed default was trained with, measured side by side in one run.

For each path it prints samples/s, frames/s, the achieved GFLOP/s of a training step against a
bfloat16 matmul peak measured here, and where a step's time goes (batch sampling, text, forward,
losses, backward, optimiser, EMA). The earlier path is rebuilt here from its parts: one token a
frame, attention through torch's fused kernel with dropout on the attention weights, a per-tensor
AdamW, an EMA loop over the tensors and captions encoded when first drawn. Both see batches of the
same crop lengths from the same data. Compare the ratios, not the seconds.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections import defaultdict

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from ..flops import matmul_peak
from ..model.blocks import MultiHeadAttention
from ..training import Trainer, parse_args

PHASES = ("batch", "text", "forward", "losses", "backward", "optimiser", "EMA")


def today(out: str, args) -> Trainer:
    return Trainer(parse_args(_train_args(out, args, args.frames_per_token)))


def earlier(out: str, args) -> Trainer:
    """The trainer as the committed default was trained: same data, earlier code path."""
    trainer = Trainer(parse_args(_train_args(out, args, 1)))
    for module in trainer.model.modules():
        if isinstance(module, MultiHeadAttention):
            module.explicit_training = False
    trainer.optim = torch.optim.AdamW(trainer.params, lr=args.lr, weight_decay=2e-5, foreach=False)
    ema_pairs = list(zip(trainer.ema.parameters(), trainer.model.parameters(), strict=True))

    @torch.no_grad()
    def loop_ema():
        decay = min(trainer.args.ema, (1 + trainer.step) / (10 + trainer.step))
        for e, p in ema_pairs:
            e.lerp_(p, 1 - decay)

    trainer._update_ema = loop_ema
    trainer.encoder.clear_cache()  # captions were encoded as they were first drawn
    return trainer


def _train_args(out: str, args, frames_per_token: int) -> list[str]:
    return [
        "--stage", "1", "--out", out, "--batch-size", str(args.batch_size), "--threads", str(args.threads),
        "--min-frames", str(args.min_frames), "--max-frames", str(args.max_frames),
        "--frames-per-token", str(frames_per_token), "--lr", str(args.lr),
    ]  # fmt: skip


def profile(trainer: Trainer, steps: int, warmup: int, seed: int) -> dict:
    """Seconds per phase summed over ``steps`` steps (after ``warmup``), samples and frames seen."""
    trainer.rng = np.random.default_rng(seed)  # the same crop lengths and clips for every path
    trainer.data.rng = np.random.default_rng(seed + 1)
    totals, marks = defaultdict(float), [0.0]

    def lap(name):
        now = time.perf_counter()
        totals[name] += now - marks[0]
        marks[0] = now

    hook = trainer.model.register_forward_hook(lambda *_: lap("forward"))
    frames = samples = 0
    try:
        for i in range(warmup + steps):
            if i == warmup:
                totals.clear()
                frames = samples = 0
            marks[0] = time.perf_counter()
            batch = trainer.samples()
            lap("batch")
            batch = trainer.with_text(batch)
            lap("text")
            trainer.train_step(batch, lap)
            frames += int(batch["mask"].sum())
            samples += batch["mask"].shape[0]
    finally:
        hook.remove()
    return {"phases": dict(totals), "samples": samples, "frames": frames}


def step_flops(trainer: Trainer) -> float:
    """FLOPs of one forward and backward pass on a batch of the bench's mean crop length."""
    a = trainer.args
    trainer.data.max_frames = (a.min_frames + a.max_frames) // 2
    idx = trainer.rng.integers(0, len(trainer.data), a.batch_size)
    from ..data.dataset import collate

    batch = trainer.with_text(collate([trainer.data[int(i)] for i in idx], trainer.normalizer))
    with FlopCounterMode(display=False) as counter:
        loss, _ = trainer.model.training_loss(batch, 1, trainer.normalizer)
        loss.backward()
    trainer.optim.zero_grad(set_to_none=True)
    return counter.get_total_flops() / int(batch["mask"].sum())  # per valid frame


def report(name: str, result: dict, flops_per_frame: float, peak: float) -> float:
    seconds = sum(result["phases"].values())
    rate = result["samples"] / seconds
    gflops = flops_per_frame * result["frames"] / seconds / 1e9
    shares = "  ".join(f"{p} {100 * result['phases'].get(p, 0.0) / seconds:4.1f}%" for p in PHASES)
    print(
        f"{name:<9} {rate:8.1f} samples/s {result['frames'] / seconds:9.0f} frames/s "
        f"{gflops:7.1f} GFLOP/s ({100 * gflops / peak:4.1f} % of peak)\n          {shares}"
    )
    return rate


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m core.tools.bench --train", description=__doc__)
    p.add_argument("--steps", type=int, default=12, help="measured steps per path")
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--batch-size", type=int, default=16)
    p.add_argument("--min-frames", type=int, default=40)
    p.add_argument("--max-frames", type=int, default=299)
    p.add_argument("--frames-per-token", type=int, default=2, help="today's token layout")
    p.add_argument("--lr", type=float, default=2e-4)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    peak = matmul_peak(torch.bfloat16)
    print(
        f"stage 1, batch {args.batch_size}, crops {args.min_frames}-{args.max_frames} frames, "
        f"{args.steps} steps a path, torch threads {torch.get_num_threads()}; "
        f"bfloat16 matmul peak {peak:.0f} GFLOP/s"
    )
    with tempfile.TemporaryDirectory() as out:
        new = today(out, args)
        new_result = profile(new, args.steps, args.warmup, args.seed)
        new_flops = step_flops(new)
        old = earlier(out, args)
        old_result = profile(old, args.steps, args.warmup, args.seed)
        old_flops = step_flops(old)
    rate_new = report(f"today (k={args.frames_per_token})", new_result, new_flops, peak)
    rate_old = report("earlier", old_result, old_flops, peak)
    text_share = old_result["phases"].get("text", 0.0)
    old_seconds = sum(old_result["phases"].values())
    warm_old = old_result["samples"] / (old_seconds - text_share)
    print(
        f"speed-up {rate_new / rate_old:.2f}x in samples/s "
        f"({rate_new / warm_old:.2f}x against the earlier path with every caption already encoded); "
        f"goal >= 5x"
    )
    return 0
