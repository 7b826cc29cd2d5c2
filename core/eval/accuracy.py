"""The evaluator's held-out retrieval accuracy: what its card states, so a reader knows how far its
embeddings can be trusted (R-precision and MM-Dist of real clips against their own captions)."""

from __future__ import annotations

import numpy as np

from . import metrics
from .network import PERSONS, VARIANTS, Evaluator, Evaluators
from .samples import Sample, SampleSource


def retrieval(evaluator: Evaluator, samples: list[Sample], batch_size: int, encoder=None, rng=None) -> dict:
    """R-precision top-1/2/3 and MM-Dist of ``samples`` (shuffled, full batches only), plus chance."""
    if len(samples) < batch_size:
        return {"batch_size": batch_size, "samples": len(samples), "note": "fewer samples than one batch"}
    order = np.random.default_rng(rng).permutation(len(samples))
    samples = [samples[i] for i in order]
    m = evaluator.embed_motions([s.motion for s in samples])
    t = evaluator.embed_texts([s.text for s in samples], encoder)
    r = metrics.r_precision(t, m, batch_size=batch_size)
    return {
        "batch_size": batch_size,
        "samples": (len(samples) // batch_size) * batch_size,
        "top1": float(r[0]),
        "top2": float(r[1]),
        "top3": float(r[2]),
        "mm_dist": metrics.mm_dist(t, m, batch_size=batch_size),
        "chance_top1": 1.0 / batch_size,
        "chance_top3": 3.0 / batch_size,
    }


def held_out_accuracy(
    evaluators: Evaluators, cache, split: str = "test", draws: int = 10, seed: int = 0, batch_sizes=(32, 96)
) -> dict:
    """Mean (and 95 % CI) over ``draws`` random draws (crops, captions, swaps, batch shuffles) of the
    retrieval metrics on every item of ``split``, per variant and batch size. A variant without
    items in the split is left out."""
    out = {}
    for variant in VARIANTS:
        try:
            src = SampleSource(cache, split, PERSONS[variant], seed=seed)
        except ValueError:
            continue
        per_bs = {}
        for bs in batch_sizes:
            runs = [retrieval(evaluators[variant], src.all_items(), bs, rng=seed + d) for d in range(draws)]
            if "top1" not in runs[0]:
                per_bs[str(bs)] = runs[0]
                continue
            row = {"batch_size": bs, "samples": runs[0]["samples"], "items": len(src), "draws": draws}
            for k in ("top1", "top2", "top3", "mm_dist"):
                mean, ci = metrics.confidence_interval([r[k] for r in runs])
                row[k], row[k + "_ci"] = mean, ci
            row["chance_top1"], row["chance_top3"] = 1.0 / bs, 3.0 / bs
            per_bs[str(bs)] = row
        out[variant] = per_bs
    return out


def format_accuracy(accuracy: dict) -> str:
    lines = []
    for split, per_variant in accuracy.items():
        for variant, per_bs in per_variant.items():
            for bs, r in per_bs.items():
                if "top1" not in r:
                    lines.append(
                        f"{split:<5} {variant:<6} batch {bs:>3}: {r.get('note')} ({r['samples']} samples)"
                    )
                    continue
                lines.append(
                    f"{split:<5} {variant:<6} batch {bs:>3} ({r['samples']} of {r['items']} items, "
                    f"{r['draws']} draws): R-precision top1 {r['top1']:.3f}±{r['top1_ci']:.3f} "
                    f"top2 {r['top2']:.3f} top3 {r['top3']:.3f}±{r['top3_ci']:.3f} "
                    f"MM-Dist {r['mm_dist']:.3f} "
                    f"(chance top1 {r['chance_top1']:.3f}, top3 {r['chance_top3']:.3f})"
                )
    return "\n".join(lines)
