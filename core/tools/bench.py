"""``python -m core.tools.bench``: how fast generation is, as ratios measured in one run.

For N = 1, 2, 4 people of 10 s at 50 steps it prints seconds per person and in total, the cost of
person k against person 1, the same scene in float32 (where the chosen precision is another), and
the ratio against a naive baseline (float32, two guidance passes per step, no inference mode) run
on the same inputs; then the sampler's achieved GFLOP/s against a matmul peak measured here in the
same float type. Numbers are for this machine at this moment: compare ratios, not seconds.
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


def run_scene(gen: Generator, people: int, seconds: float, steps: int, precision: str) -> list[float]:
    """Seconds per person for one scene."""
    frames = int(seconds * layout.FPS)
    request = SceneRequest(
        [PersonSpec(PROMPTS[k % len(PROMPTS)], frames) for k in range(people)],
        "two people meet",
        SamplerSettings(steps=steps, seed=0, precision=precision),
    )
    return per_person_seconds(gen, request)


CROWD_PROMPTS = (
    "a person walks forward",
    "a person waves with the right hand",
    "a person stands and talks",
    "a person jogs in place",
)


def crowd_request(people: int, seconds: float, steps: int, max_conditions: int) -> SceneRequest:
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
    settings = SamplerSettings(steps=steps, seed=0, max_conditions=max_conditions)
    return SceneRequest(specs, "", settings)


def per_person_seconds(gen: Generator, request: SceneRequest) -> list[float]:
    marks = [time.perf_counter()]

    def progress(k, n, step, total):
        if step == total:
            marks.append(time.perf_counter())

    gen.generate(request, progress)
    return [b - a for a, b in zip(marks[:-1], marks[1:], strict=True)]


def crowd_bench(gen: Generator, sizes: list[int], steps: int, everyone: bool, repeats: int = 2) -> None:
    default = SamplerSettings().max_conditions
    modes = [default] + ([0] if everyone else [])
    print(
        f"\n{'people':>6} {'reacts to':>10} {'total s':>8} {'per person s':>13} {'2-5 s':>7} "
        f"{'last 4 s':>9} {'last/2-5':>9} {'peak MiB':>9}"
    )
    for k in modes:  # bounded first: the peak memory column is the process's peak so far
        for n in sizes:
            runs = [per_person_seconds(gen, crowd_request(n, 4.0, steps, k)) for _ in range(repeats)]
            cost = [min(each) for each in zip(*runs, strict=True)]
            early = sum(cost[1:5]) / len(cost[1:5])
            late = sum(cost[-4:]) / 4
            peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
            label = f"nearest {k}" if k else "everyone"
            print(
                f"{n:>6} {label:>10} {sum(cost):>8.1f} {sum(cost) / n:>13.2f} {early:>7.2f} {late:>9.2f} "
                f"{late / early:>8.2f}x {peak:>9.0f}"
            )
    print(f"goals: last/2-5 <= 1.3; 32 people x 4 s at {steps} steps <= 90 s on a 2-core CPU")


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
    p.add_argument("--steps", type=int, default=50)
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
    for precision in {args.precision, "float32"}:
        run_scene(gen, 1, 1.0, 2, precision)  # warm up: text encoder, allocator, the model's copy
    if args.crowd:
        sizes = [8, 16, 32] if args.people == [1, 2, 4] else args.people
        crowd_bench(gen, sizes, args.steps, args.everyone, max(1, args.repeats))
        return 0
    frames = int(args.seconds * layout.FPS)
    print(
        f"\n{'people':>6} {'total s':>8} {'per person s':>13} {'float32 s':>10} {'baseline s':>11} "
        f"{'speed-up':>9}  person k / person 1"
    )
    for n in args.people:
        fast = run_scene(gen, n, args.seconds, args.steps, args.precision)
        full = fast if dtype == torch.float32 else run_scene(gen, n, args.seconds, args.steps, "float32")
        slow = run_scene(NaiveBaseline(gen), n, args.seconds, args.steps, "float32")
        ratios = " ".join(f"{f / fast[0]:.2f}" for f in fast)
        print(
            f"{n:>6} {sum(fast):>8.2f} {sum(fast) / n:>13.2f} {sum(full):>10.2f} {sum(slow):>11.2f} "
            f"{sum(slow) / sum(fast):>8.2f}x  {ratios}"
        )
    peak = matmul_peak(dtype)
    n = max(args.people)
    fast = run_scene(gen, n, args.seconds, args.steps, args.precision)
    flops = sum(denoiser_flops(gen, frames, k) for k in range(n)) * args.steps
    achieved = flops / sum(fast) / 1e9
    print(
        f"\nsampler: {flops / 1e9:.1f} GFLOP for {n} people in {sum(fast):.2f} s = {achieved:.1f} GFLOP/s; "
        f"{dtype_name} matmul peak {peak:.1f} GFLOP/s ({100 * achieved / peak:.0f} % of peak)"
    )
    goal = 10.0
    print(f"goal: 4 people x 10 s in <= {goal:.0f} s total" if 4 in args.people else "")
    return 0


if __name__ == "__main__":
    sys.exit(main())
