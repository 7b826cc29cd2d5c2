"""``python -m core.tools.bench``: how fast generation is, as ratios measured in one run.

For N = 1, 2, 4 people of 10 s it prints seconds in total with the product's default sampler
(fast: few steps of the guidance-distilled student, one pass a step) and with Quality (the paper's
50 DDIM steps, two guidance passes a step), the speed-up of one against the other, the default in
float32 (where the chosen precision is another) and the cost of person k against person 1;
``--baseline`` adds a naive Quality (float32, two separate guidance passes, no inference mode).
Then the sampler's achieved GFLOP/s against a matmul peak measured here in the same float type.
Numbers are for this machine at this moment: compare ratios, not seconds.
``--train`` measures training instead (``core.tools.bench_train``). ``--crowd`` measures crowds of
8, 16 and 32 people x 4 s laid out as Add Crowd does (scattered 1 m apart): total and per-person
cost, the last four people's cost against persons 2-5 (bounded conditioning keeps it flat), and the
process's peak memory; ``--everyone`` adds the same crowds conditioned on everyone before them.
Each crowd runs ``--repeats`` times (the same work each time) and each person's cost is its
fastest run: on a shared CPU one run's per-person times vary by a third.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import resource
import sys
import time

import torch
from torch.utils.flop_counter import FlopCounterMode

from .. import layout
from ..crowd import CrowdLayout, facings, positions
from ..flops import matmul_peak
from ..generate import Generator, default_checkpoint
from ..model.precision import PRECISIONS, resolve
from ..model.sampler import guided_denoiser_unbatched
from ..scene import PersonSpec, Placement, SamplerSettings, SceneRequest

PROMPTS = (
    "a person waves with the right hand",
    "a person walks up to them",
    "a person claps",
    "a person bows",
)


class NaiveBaseline(Generator):
    """What the speed-up is measured against: two guidance passes a step and autograd's
    bookkeeping (no inference mode), run in float32 on the model ``gen`` has loaded."""

    guide = staticmethod(guided_denoiser_unbatched)
    sampling_mode = staticmethod(contextlib.nullcontext)

    def __init__(self, gen: Generator):  # shares gen's weights, caches and lock
        self.__dict__ = gen.__dict__


def run_scene(gen: Generator, people: int, seconds: float, settings: SamplerSettings) -> list[float]:
    """Seconds per person for one scene."""
    frames = int(seconds * layout.FPS)
    request = SceneRequest(
        [PersonSpec(PROMPTS[k % len(PROMPTS)], frames) for k in range(people)], "two people meet", settings
    )
    return per_person_seconds(gen, request)


CROWD_PROMPTS = (
    "a person walks forward",
    "a person waves with the right hand",
    "a person stands and talks",
    "a person jogs in place",
)


def crowd_request(people: int, seconds: float, settings: SamplerSettings, conditions: int) -> SceneRequest:
    """A crowd scattered 1 m apart over a disc that holds it at a third of its densest packing."""
    lay = CrowdLayout(people, "scatter", "circle", (math.sqrt(people) * 0.9,) * 2, spacing=1.0, seed=0)
    ground = positions(lay)
    faces = facings(ground, lay)
    frames = int(seconds * layout.FPS)
    specs = [
        PersonSpec(
            CROWD_PROMPTS[k % len(CROWD_PROMPTS)],
            frames,
            placement=Placement(float(x), float(z), math.atan2(float(fx), float(fz))),
        )
        for k, ((x, z), (fx, fz)) in enumerate(zip(ground, faces, strict=True))
    ]
    return SceneRequest(specs, "", dataclasses.replace(settings, max_conditions=conditions))


def per_person_seconds(gen: Generator, request: SceneRequest) -> list[float]:
    marks = [time.perf_counter()]

    def progress(k, n, step, total):
        if step == total:
            marks.append(time.perf_counter())

    gen.generate(request, progress)
    return [b - a for a, b in zip(marks[:-1], marks[1:], strict=True)]


def crowd_bench(
    gen: Generator, sizes: list[int], settings: SamplerSettings, everyone: bool, repeats: int = 2
) -> None:
    default = SamplerSettings().max_conditions
    modes = [default] + ([0] if everyone else [])
    print(
        f"\n{'people':>6} {'reacts to':>10} {'total s':>8} {'per person s':>13} {'2-5 s':>7} "
        f"{'last 4 s':>9} {'last/2-5':>9} {'peak MiB':>9}"
    )
    for k in modes:  # bounded first: the peak memory column is the process's peak so far
        for n in sizes:
            runs = [per_person_seconds(gen, crowd_request(n, 4.0, settings, k)) for _ in range(repeats)]
            cost = [min(each) for each in zip(*runs, strict=True)]
            early = sum(cost[1:5]) / len(cost[1:5])
            late = sum(cost[-4:]) / 4
            peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
            label = f"nearest {k}" if k else "everyone"
            print(
                f"{n:>6} {label:>10} {sum(cost):>8.1f} {sum(cost) / n:>13.2f} {early:>7.2f} {late:>9.2f} "
                f"{late / early:>8.2f}x {peak:>9.0f}"
            )
    mode = "Quality" if settings.is_quality else f"the default ({settings.steps} steps)"
    print(f"goals: last/2-5 <= 1.3; 32 people x 4 s with {mode} <= 15 s on a 2-core CPU")


def denoiser_flops(gen: Generator, frames: int, conditions: int) -> float:
    """FLOPs of one guided model call (both halves) with ``conditions`` people as conditions,
    counted on the float32 model: the same operations whatever the float type."""
    x = torch.randn(2, frames, layout.FEATURE_DIM)
    t = torch.full((2,), 500)
    text = torch.randn(2, gen.model.config.text_dim)
    mask = torch.ones(2, frames, dtype=torch.bool)
    cond = torch.randn(2, conditions, frames, layout.FEATURE_DIM) if conditions else None
    cmask = torch.ones(2, conditions, frames, dtype=torch.bool) if conditions else None
    with torch.inference_mode(), FlopCounterMode(display=False) as counter:
        gen.model(x, t, text, mask, cond, cmask)
    return counter.get_total_flops()


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--train" in argv:  # the training bench has options of its own
        from . import bench_train

        return bench_train.main([a for a in argv if a != "--train"])
    p = argparse.ArgumentParser(prog="python -m core.tools.bench", description=__doc__)
    p.add_argument(
        "--train", action="store_true", help="training throughput instead (see core.tools.bench_train)"
    )
    p.add_argument("--crowd", action="store_true", help="crowds of 8, 16 and 32 people instead")
    p.add_argument("--everyone", action="store_true", help="with --crowd: also condition on everyone")
    p.add_argument("--checkpoint", default=str(default_checkpoint()))
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--steps", type=int, help="steps of the default sampler (default: the product's)")
    p.add_argument("--quality", action="store_true", help="with --crowd: Quality instead of the default")
    p.add_argument("--baseline", action="store_true", help="also a naive Quality (two separate passes)")
    p.add_argument("--people", type=int, nargs="+", default=[1, 2, 4])
    p.add_argument("--repeats", type=int, default=2, help="with --crowd: runs per crowd (fastest counts)")
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--precision", choices=PRECISIONS, default="auto", help="the denoiser's float type")
    args = p.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    gen = Generator(args.checkpoint)
    dtype = resolve(args.precision)
    dtype_name = str(dtype).removeprefix("torch.")
    params = sum(p.numel() for p in gen.model.parameters())
    print(
        f"model {args.checkpoint}: {params / 1e6:.1f} M parameters, torch threads {torch.get_num_threads()}, "
        f"precision {args.precision} = {dtype_name}"
    )

    def chosen(quality: bool, precision: str) -> SamplerSettings:
        """The default sampler (``--steps`` where given) or Quality, in ``precision``."""
        return SamplerSettings.chosen(quality, args.steps, seed=0, precision=precision)

    for precision in {args.precision, "float32"}:  # warm up: text encoder, allocator, the model's copies
        run_scene(gen, 1, 1.0, dataclasses.replace(chosen(False, precision), steps=2))
        run_scene(gen, 1, 1.0, dataclasses.replace(chosen(True, precision), steps=2))
    if args.crowd:
        sizes = [8, 16, 32] if args.people == [1, 2, 4] else args.people
        settings = chosen(args.quality, args.precision)
        crowd_bench(gen, sizes, settings, args.everyone, max(1, args.repeats))
        return 0
    frames = int(args.seconds * layout.FPS)
    default = chosen(False, args.precision)
    one_pass = gen.one_pass(default)
    passes = "one pass a step (distilled student)" if one_pass else "two passes a step (no student)"
    print(f"default: {default.sampler} {default.steps} steps, {passes}; Quality: ddim 50 steps, two passes")
    print(
        f"\n{'people':>6} {'default s':>10} {'Quality s':>10} {'speed-up':>9} {'float32 s':>10}"
        + (f" {'naive s':>8}" if args.baseline else "")
        + "  person k / person 1"
    )
    for n in args.people:
        fast = run_scene(gen, n, args.seconds, default)
        full = fast
        if dtype != torch.float32:
            full = run_scene(gen, n, args.seconds, chosen(False, "float32"))
        quality = run_scene(gen, n, args.seconds, chosen(True, args.precision))
        naive = ""
        if args.baseline:
            slow = run_scene(NaiveBaseline(gen), n, args.seconds, chosen(True, "float32"))
            naive = f" {sum(slow):>8.2f}"
        ratios = " ".join(f"{f / fast[0]:.2f}" for f in fast)
        print(
            f"{n:>6} {sum(fast):>10.2f} {sum(quality):>10.2f} {sum(quality) / sum(fast):>8.2f}x "
            f"{sum(full):>10.2f}{naive}  {ratios}"
        )
    peak = matmul_peak(dtype)
    n = max(args.people)
    fast = run_scene(gen, n, args.seconds, default)
    calls = default.steps * (1 if one_pass else 2)
    flops = sum(denoiser_flops(gen, frames, k) for k in range(n)) / 2 * calls
    achieved = flops / sum(fast) / 1e9
    print(
        f"\nsampler: {flops / 1e9:.1f} GFLOP for {n} people in {sum(fast):.2f} s = {achieved:.1f} GFLOP/s; "
        f"{dtype_name} matmul peak {peak:.1f} GFLOP/s ({100 * achieved / peak:.0f} % of peak)"
    )
    if 4 in args.people:
        print("goal: 4 people x 10 s in <= 2 s total on two float32 cores, >= 8x faster than Quality")
    return 0


if __name__ == "__main__":
    sys.exit(main())
