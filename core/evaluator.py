"""A contrastive text-motion evaluator in the style of InterCLIP (reference §5.1), sized for a CPU.

Every protocol metric (FID, R-precision, MM-Dist, Diversity, MultiModality) is computed on this
model's embeddings, so it is trained on the train split only and shipped with a card that states
its held-out retrieval accuracy. Two variants share one file:

* ``single``: one person, 258-d per frame (the 262-d features without the 4 foot contacts);
  matched against that person's own caption.
* ``pair``: two people, 516-d per frame (both persons' 258, in the order given); matched against
  the interaction caption, as the protocol does.

Differences from InterCLIP, all for CPU cost: d = 192 and 3 layers instead of 1024 and 8; a
``frames_per_token`` of 4 (each token is a linear map of 4 consecutive frames, so a 299-frame
clip is 75 tokens at 7.5 tokens per second); the text side is the frozen MiniLM sentence vector
(core.text) under a small MLP instead of CLIP's token embeddings under a transformer; the
un-normalised input features are standardised inside the model by stored training statistics.
As in InterCLIP both embeddings are L2-normalised and multiplied by ``latent_scale``, whose
square is the contrastive logit scale, and the evaluator takes **un-normalised** features
(ground truth as stored, generations after denormalisation).

Training is symmetric InfoNCE in which the targets of a row are *every* caption in the batch
that is a valid caption of that motion (and vice versa), so templated captions shared by several
clips are not pushed apart as false negatives.

``python -m core.evaluator train --cache cache/dataset --out core/weights/evaluator --minutes 12``
trains (``--resume`` continues); ``python -m core.evaluator accuracy`` reports held-out retrieval.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from . import layout, motion
from .provenance import git_commit

FORMAT = "freemotion-evaluator"
VERSION = 1
PERSON_DIM = layout.CONTACTS.start  # 258: positions, velocities, rotations; contacts dropped
MAX_FEATURE_FRAMES = layout.MAX_FRAMES - 1  # 299
VARIANTS = ("single", "pair")
PERSONS = {"single": 1, "pair": 2}
REPO = Path(__file__).resolve().parents[1]


# --- the model --------------------------------------------------------------------------------------


@dataclass
class EvaluatorConfig:
    persons: int = 1
    latent_dim: int = 192
    num_layers: int = 3
    num_heads: int = 4
    ff_size: int = 384
    dropout: float = 0.1
    embed_dim: int = 256
    text_dim: int = 384  # the MiniLM sentence vector
    text_hidden: int = 512
    frames_per_token: int = 4
    max_tokens: int = 128  # rows of the positional table (the query token included)
    init_logit_scale: float = 1 / 0.07  # CLIP's initial temperature
    max_logit_scale: float = 100.0

    @property
    def input_dim(self) -> int:
        return self.persons * PERSON_DIM

    @classmethod
    def tiny(cls, **overrides) -> EvaluatorConfig:
        """For tests only."""
        base = cls(latent_dim=32, num_layers=1, num_heads=2, ff_size=64, embed_dim=16, text_hidden=32)
        return replace(base, **overrides)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> EvaluatorConfig:
        known = set(cls.__dataclass_fields__)
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown evaluator config fields: {sorted(unknown)}")
        return cls(**d)


def sinusoidal(length: int, dim: int) -> torch.Tensor:
    """The transformer's fixed positional table [length, dim] (sin on even, cos on odd columns)."""
    pos = torch.arange(length, dtype=torch.float32)[:, None]
    freq = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim))
    table = torch.zeros(length, dim)
    table[:, 0::2] = torch.sin(pos * freq)
    table[:, 1::2] = torch.cos(pos * freq[: dim // 2])
    return table


def strip_contacts(features: np.ndarray | torch.Tensor):
    """[..., 262] -> [..., 258]: the foot contacts are left out, as InterCLIP does."""
    return features[..., :PERSON_DIM]


class MotionEncoder(nn.Module):
    """[B, T, persons*258] standardised frames + frame mask [B, T] -> [B, embed_dim] (not normalised).

    Frames are grouped ``frames_per_token`` at a time into tokens; a learned query token is
    prepended, sinusoidal positions are added, padded tokens are masked out of attention, and the
    query's output (after a LayerNorm) is projected to the embedding.
    """

    def __init__(self, config: EvaluatorConfig):
        super().__init__()
        c = config
        self.config = c
        self.input = nn.Linear(c.input_dim * c.frames_per_token, c.latent_dim)
        self.query = nn.Parameter(torch.randn(1, 1, c.latent_dim) * 0.02)
        self.register_buffer("pe", sinusoidal(c.max_tokens, c.latent_dim), persistent=False)
        self.dropout = nn.Dropout(c.dropout)
        layer = nn.TransformerEncoderLayer(
            c.latent_dim, c.num_heads, c.ff_size, c.dropout, activation="gelu", batch_first=True
        )
        self.transformer = nn.TransformerEncoder(layer, c.num_layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(c.latent_dim)
        self.out = nn.Linear(c.latent_dim, c.embed_dim)

    def tokens(self, x: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Group frames into tokens: ([B, N, k*D] with padded frames zeroed, token mask [B, N])."""
        k = self.config.frames_per_token
        B, T, D = x.shape
        pad = (-T) % k
        x = torch.where(mask[..., None], x, torch.zeros((), dtype=x.dtype))
        if pad:
            x = F.pad(x, (0, 0, 0, pad))
            mask = F.pad(mask, (0, pad), value=False)
        n = (T + pad) // k
        return x.reshape(B, n, k * D), mask.reshape(B, n, k).any(-1)

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        tokens, valid = self.tokens(x, mask.bool())
        B, N, _ = tokens.shape
        if self.config.max_tokens < N + 1:
            raise ValueError(f"{N} tokens exceed the evaluator's {self.config.max_tokens - 1}")
        h = torch.cat([self.query.expand(B, 1, -1), self.input(tokens)], 1) + self.pe[: N + 1]
        keep = torch.cat([torch.ones(B, 1, dtype=torch.bool, device=valid.device), valid], 1)
        h = self.transformer(self.dropout(h), src_key_padding_mask=~keep)
        return self.out(self.norm(h[:, 0]))


class TextHead(nn.Module):
    """Frozen MiniLM sentence vector [B, 384] -> [B, embed_dim] (not normalised)."""

    def __init__(self, config: EvaluatorConfig):
        super().__init__()
        c = config
        self.net = nn.Sequential(
            nn.Linear(c.text_dim, c.text_hidden),
            nn.GELU(),
            nn.Dropout(c.dropout),
            nn.Linear(c.text_hidden, c.text_hidden),
            nn.GELU(),
            nn.Linear(c.text_hidden, c.embed_dim),
        )

    def forward(self, text: torch.Tensor) -> torch.Tensor:
        return self.net(text)


class Evaluator(nn.Module):
    """One variant (``persons`` 1 or 2): motion and text encoders sharing one embedding space.

    Embeddings are unit vectors times ``latent_scale`` (InterCLIP's convention); the contrastive
    logits are their dot products, i.e. ``latent_scale**2`` times the cosine similarity.
    """

    def __init__(
        self, config: EvaluatorConfig, mean: np.ndarray | None = None, std: np.ndarray | None = None
    ):
        super().__init__()
        self.config = config
        self.motion = MotionEncoder(config)
        self.text = TextHead(config)
        self.log_logit_scale = nn.Parameter(torch.tensor(math.log(config.init_logit_scale)))
        mean = np.zeros(layout.FEATURE_DIM) if mean is None else np.asarray(mean)
        std = np.ones(layout.FEATURE_DIM) if std is None else np.asarray(std)
        # Standardisation of one person's 258 dims, stored with the weights.
        self.register_buffer(
            "feature_mean", torch.as_tensor(strip_contacts(mean), dtype=torch.float32).clone()
        )
        self.register_buffer(
            "feature_std",
            torch.as_tensor(
                np.maximum(strip_contacts(std), motion.Normalizer.MIN_STD), dtype=torch.float32
            ).clone(),
        )

    @property
    def logit_scale(self) -> torch.Tensor:
        return self.log_logit_scale.clamp(max=math.log(self.config.max_logit_scale)).exp()

    @property
    def latent_scale(self) -> torch.Tensor:
        return self.logit_scale.sqrt()

    def prepare(self, features: torch.Tensor) -> torch.Tensor:
        """Un-normalised [B, T, persons, 262] (or [B, T, 262] for one person) -> [B, T, persons*258]."""
        P = self.config.persons
        if features.dim() == 3:
            features = features[:, :, None]
        if features.dim() != 4 or features.shape[2] != P or features.shape[3] != layout.FEATURE_DIM:
            raise ValueError(
                f"expected [B, T, {P}, {layout.FEATURE_DIM}] features, got {tuple(features.shape)}"
            )
        x = (strip_contacts(features) - self.feature_mean) / self.feature_std
        return x.reshape(x.shape[0], x.shape[1], P * PERSON_DIM)

    def encode_motion(self, features: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """[B, T, persons, 262] un-normalised features, frame mask [B, T] -> [B, embed_dim]."""
        return F.normalize(self.motion(self.prepare(features), mask), dim=-1) * self.latent_scale

    def encode_text(self, text_vectors: torch.Tensor) -> torch.Tensor:
        """MiniLM vectors [B, 384] -> [B, embed_dim]."""
        return F.normalize(self.text(text_vectors), dim=-1) * self.latent_scale

    # --- numpy conveniences for evaluation ---------------------------------------------------------

    @torch.no_grad()
    def embed_motions(self, motions: list[np.ndarray], batch_size: int = 64) -> np.ndarray:
        """Embeddings [N, embed_dim] (float64) of un-normalised clips [T, persons, 262] (or [T, 262]).

        Evaluation mode; clips are batched in order of length, so padding stays small; the result
        does not depend on the batching (padded frames are masked and zeroed).
        """
        was_training = self.training
        self.eval()
        out = np.zeros((len(motions), self.config.embed_dim))
        order = sorted(range(len(motions)), key=lambda i: len(motions[i]))
        for s in range(0, len(order), batch_size):
            idx = order[s : s + batch_size]
            x, mask = pad_motions([motions[i] for i in idx], self.config.persons)
            out[idx] = self.encode_motion(x, mask).double().numpy()
        self.train(was_training)
        return out

    @torch.no_grad()
    def embed_texts(self, texts: list[str], encoder=None) -> np.ndarray:
        """Embeddings [N, embed_dim] (float64) of captions, through the shared MiniLM encoder."""
        was_training = self.training
        self.eval()
        vectors = text_vectors(texts, encoder)
        out = self.encode_text(vectors).double().numpy()
        self.train(was_training)
        return out


def text_vectors(texts: list[str], encoder=None) -> torch.Tensor:
    """MiniLM sentence vectors [N, 384] of ``texts`` (core.text's process-wide encoder by default)."""
    if encoder is None:
        from .text import get_encoder

        encoder = get_encoder()
    return encoder.encode(list(texts))


def pad_motions(motions: list[np.ndarray], persons: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Zero-pad clips [T_i, persons, 262] (or [T_i, 262]) to ([B, T, persons, 262], mask [B, T])."""
    if not motions:
        raise ValueError("no motions to pad")
    T = max(len(m) for m in motions)
    x = np.zeros((len(motions), T, persons, layout.FEATURE_DIM), np.float32)
    mask = np.zeros((len(motions), T), bool)
    for i, m in enumerate(motions):
        m = np.asarray(m, dtype=np.float32)
        if m.ndim == 2:
            m = m[:, None]
        if m.shape[1:] != (persons, layout.FEATURE_DIM):
            raise ValueError(f"clip {i} has shape {m.shape}, expected [T, {persons}, {layout.FEATURE_DIM}]")
        x[i, : len(m)] = m
        mask[i, : len(m)] = True
    return torch.from_numpy(x), torch.from_numpy(mask)


def positives(captions: list[frozenset[str]], texts: list[str]) -> torch.Tensor:
    """[B, B] bool: entry (i, j) when text j is a valid caption of motion i or text i of motion j.

    The diagonal is always true. These are the targets of the contrastive loss, so that two clips
    sharing a templated caption are not treated as negatives of each other.
    """
    B = len(texts)
    pos = torch.eye(B, dtype=torch.bool)
    for i in range(B):
        for j in range(B):
            if texts[j] == texts[i] or texts[j] in captions[i]:
                pos[i, j] = True
    return pos | pos.T


def contrastive_loss(motion_emb: torch.Tensor, text_emb: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
    """Symmetric InfoNCE with soft targets spread uniformly over each row's (column's) positives."""
    logits = motion_emb @ text_emb.T  # latent_scale^2 * cosine
    pos = pos.to(logits.dtype)
    m2t = -(pos / pos.sum(1, keepdim=True) * F.log_softmax(logits, 1)).sum(1).mean()
    t2m = -(pos.T / pos.T.sum(1, keepdim=True) * F.log_softmax(logits.T, 1)).sum(1).mean()
    return 0.5 * (m2t + t2m)


# --- the bundle of both variants on disk -------------------------------------------------------------


@dataclass
class Evaluators:
    """Both variants plus the card metadata (training data, steps, accuracy)."""

    single: Evaluator
    pair: Evaluator
    text_encoder: str = "sentence-transformers/all-MiniLM-L6-v2"
    metadata: dict = field(default_factory=dict)

    def __getitem__(self, variant: str) -> Evaluator:
        if variant not in VARIANTS:
            raise KeyError(f"no evaluator variant {variant!r}; use one of {VARIANTS}")
        return getattr(self, variant)

    def eval(self) -> Evaluators:
        self.single.eval()
        self.pair.eval()
        return self


def weight_paths(path) -> tuple[Path, Path]:
    """(``x.safetensors``, ``x.json``) for ``path`` with or without the suffix."""
    path = Path(path)
    weights = path if path.suffix == ".safetensors" else path.with_name(path.name + ".safetensors")
    return weights, weights.with_suffix(".json")


def save_evaluators(path, evaluators: Evaluators) -> tuple[Path, Path]:
    from safetensors.torch import save_file

    weights_path, card_path = weight_paths(path)
    tensors = {}
    for v in VARIANTS:
        for k, t in evaluators[v].state_dict().items():
            tensors[f"{v}.{k}"] = t.detach().to("cpu", torch.float32).contiguous()
    card = {
        "format": FORMAT,
        "version": VERSION,
        "configs": {v: evaluators[v].config.to_dict() for v in VARIANTS},
        "text_encoder": evaluators.text_encoder,
        "metadata": evaluators.metadata,
    }
    text = json.dumps(card, indent=2, default=str)
    weights_path.parent.mkdir(parents=True, exist_ok=True)
    save_file(tensors, str(weights_path), metadata={"format": FORMAT, "version": str(VERSION)})
    card_path.write_text(text + "\n", encoding="utf-8")
    return weights_path, card_path


def load_evaluators(path) -> Evaluators:
    """Both variants in evaluation mode; strict about the format, version and every tensor."""
    from safetensors.torch import load_file

    weights_path, card_path = weight_paths(path)
    for p in (weights_path, card_path):
        if not p.is_file():
            raise FileNotFoundError(
                f"evaluator file not found: {p} (train it with `python -m core.evaluator train`)"
            )
    card = json.loads(card_path.read_text(encoding="utf-8"))
    if card.get("format") != FORMAT or card.get("version") != VERSION:
        raise ValueError(f"{card_path} is not a {FORMAT} version {VERSION} card")
    tensors = load_file(str(weights_path))
    built = {}
    for v in VARIANTS:
        ev = Evaluator(EvaluatorConfig.from_dict(card["configs"][v]))
        prefix = f"{v}."
        ev.load_state_dict(
            {k[len(prefix) :]: t for k, t in tensors.items() if k.startswith(prefix)}, strict=True
        )
        built[v] = ev.eval()
    return Evaluators(built["single"], built["pair"], card.get("text_encoder", ""), card.get("metadata", {}))


# --- samples from the dataset cache ------------------------------------------------------------------


@dataclass
class Sample:
    """One evaluator sample: motion [T, persons, 262] un-normalised, in the first person's (or the
    reference person's) canonical frame; ``text`` the caption it is matched against; ``captions``
    every caption valid for it; ``person_texts`` one caption per person (the generation prompts);
    ``interaction`` the interaction caption ('' for one person); ``key`` the clip or pair id."""

    motion: np.ndarray
    text: str
    captions: frozenset[str]
    person_texts: tuple[str, ...]
    interaction: str
    key: str


def _window(rng: np.random.Generator, frames: int, length: int) -> slice:
    if frames <= length:
        return slice(0, frames)
    s = int(rng.integers(0, frames - length + 1))
    return slice(s, s + length)


def _pick(rng: np.random.Generator, texts: list[str]) -> str:
    return texts[int(rng.integers(len(texts)))] if texts else ""


class SampleSource:
    """Random samples of one split for one variant, like the training datasets of core.data.

    ``persons`` 1: every person of the split's clips (pair partners too), captioned by its own
    texts. ``persons`` 2: the split's real pairs (a fraction ``real_fraction`` of the draws) and
    synthetic pairs, captioned by the interaction texts, with a random reference person and a
    random person order (the protocol's swaps). ``mirror``: left-right mirroring half of the time,
    texts mirrored with it (training only; the protocol evaluates unmirrored clips).
    """

    def __init__(
        self,
        cache,
        split: str,
        persons: int,
        seed: int = 0,
        mirror: bool = False,
        max_frames: int = MAX_FEATURE_FRAMES,
        real_fraction: float = 0.05,
    ):
        self.cache, self.split, self.persons = cache, split, persons
        self.rng = np.random.default_rng(seed)
        self.mirror, self.max_frames = mirror, max_frames
        clips = cache.clips(split)
        if persons == 1:
            self.items = [(c, "start", c["texts"]) for c in clips]
            self.items += [(c, "partner_start", c["partner_texts"]) for c in clips if "partner_start" in c]
            self.items = [it for it in self.items if it[2]]
            self.real, self.synthetic = [], []
            if not self.items:
                raise ValueError(f"no captioned clips in split {split!r}")
        elif persons == 2:
            by_id = {c["id"]: c for c in cache.manifest["clips"]}
            self.real = [c for c in clips if "partner_start" in c and c.get("interaction_texts")]
            self.synthetic = [
                (p, by_id[p["a"]], by_id[p["b"]])
                for p in cache.manifest.get("synthetic_pairs", [])
                if p["split"] == split and p.get("interaction_texts")
            ]
            if not self.real and not self.synthetic:
                raise ValueError(f"no pairs in split {split!r}")
            self.real_fraction = real_fraction if self.real and self.synthetic else float(bool(self.real))
            self.items = [("real", i) for i in range(len(self.real))]
            self.items += [("synthetic", i) for i in range(len(self.synthetic))]
        else:
            raise ValueError(f"persons must be 1 or 2, not {persons}")

    def __len__(self) -> int:
        return len(self.items)

    def draw(self) -> Sample:
        """A random sample (random item, crop, caption, mirroring, reference and order)."""
        if self.persons == 1:
            return self.make(int(self.rng.integers(len(self.items))))
        if self.rng.random() < self.real_fraction:
            return self.make(int(self.rng.integers(len(self.real))))
        return self.make(len(self.real) + int(self.rng.integers(len(self.synthetic))))

    def make(self, index: int) -> Sample:
        """Item ``index`` with a random crop, caption (and, for pairs, reference and order)."""
        from .data.captions import mirror_text
        from .data.dataset import recanonicalize, rigid
        from .rotations import y_rotation

        rng = self.rng
        if self.persons == 1:
            entry, key, texts = self.items[index]
            people = [self.cache.clip(entry, key)[_window(rng, entry["frames"], self.max_frames)]]
            person_texts, captions, inter = [texts], texts, []
            name = entry["id"] + ("/partner" if key == "partner_start" else "")
        else:
            kind, i = self.items[index]
            if kind == "real":
                c = self.real[i]
                w = _window(rng, c["frames"], self.max_frames)
                people = [self.cache.clip(c, "start")[w], self.cache.clip(c, "partner_start")[w]]
                person_texts, inter, name = [c["texts"], c["partner_texts"]], c["interaction_texts"], c["id"]
            else:
                p, ca, cb = self.synthetic[i]
                n = min(ca["frames"], cb["frames"], self.max_frames)
                (a,) = recanonicalize(self.cache.clip(ca)[_window(rng, ca["frames"], n)])
                (b,) = recanonicalize(self.cache.clip(cb)[_window(rng, cb["frames"], n)])
                b = rigid(b, y_rotation(p["heading"]), np.array([p["offset"][0], 0.0, p["offset"][1]]))
                people, person_texts, inter = [a, b], [ca["texts"], cb["texts"]], p["interaction_texts"]
                name = f"{p['a']}+{p['b']}"
            captions = inter
        if self.mirror and rng.random() < 0.5:
            people = [motion.mirror_features(f) for f in people]
            person_texts = [[mirror_text(t) for t in ts] for ts in person_texts]
            captions = [mirror_text(t) for t in captions]
            inter = [mirror_text(t) for t in inter]
        chosen = [_pick(rng, ts) for ts in person_texts]
        if self.persons == 1:
            (feats,) = recanonicalize(people[0])
            return Sample(feats[:, None], chosen[0], frozenset(captions), tuple(chosen), "", name)
        if rng.random() < 0.5:  # which person defines the frame
            people = recanonicalize(people[0], people[1])
        else:
            people = recanonicalize(people[1], people[0])[::-1]
        if rng.random() < 0.5:  # person order (the protocol's swap)
            people, chosen = people[::-1], chosen[::-1]
        interaction = _pick(rng, list(inter))
        return Sample(np.stack(people, 1), interaction, frozenset(captions), tuple(chosen), interaction, name)

    def batch(self, size: int, pool: int = 4) -> list[list[Sample]]:
        """``pool`` batches of ``size`` random samples, grouped by length so that padding is small."""
        samples = sorted((self.draw() for _ in range(size * pool)), key=lambda s: len(s.motion))
        batches = [samples[i * size : (i + 1) * size] for i in range(pool)]
        self.rng.shuffle(batches)
        return batches

    def all_items(self, limit: int | None = None) -> list[Sample]:
        """One sample of every item (a random crop and caption each), at most ``limit``, in item order."""
        n = len(self.items) if limit is None else min(limit, len(self.items))
        return [self.make(i) for i in range(n)]


# --- held-out retrieval -------------------------------------------------------------------------------


def retrieval(evaluator: Evaluator, samples: list[Sample], batch_size: int, encoder=None, rng=None) -> dict:
    """R-precision top-1/2/3 and MM-Dist of ``samples`` (shuffled, full batches only), plus chance."""
    from . import metrics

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
    from . import metrics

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


# --- training ---------------------------------------------------------------------------------------------


def lr_at(step: int, total: int, base: float, warmup: int) -> float:
    if step < warmup:
        return base * (step + 1) / warmup
    return base * 0.5 * (1 + math.cos(math.pi * min(1.0, (step - warmup) / max(1, total - warmup))))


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
        from safetensors.torch import save_file

        meta = {
            "steps": self.step,
            "batch_size": self.args.batch_size,
            "train_seconds": round(self.elapsed, 1),
            "git_commit": git_commit(),
            "trained_on": "train split only",
            "data": {
                "cache": str(self.args.cache),
                "cache_version": self.cache.manifest.get("version"),
                "licences": self.cache.manifest.get("licences", []),
                "statistics": self.cache.manifest.get("statistics", {}),
                "train_items": {v: len(s) for v, s in self.sources.items()},
            },
        }
        if accuracy is not None:
            meta["held_out_accuracy"] = accuracy
        save_evaluators(self.out, Evaluators(self.models["single"], self.models["pair"], metadata=meta))
        self.work.mkdir(parents=True, exist_ok=True)
        tensors = {}
        for v, opt in self.optims.items():
            for i, p in enumerate(self.models[v].parameters()):
                st = opt.state.get(p, {})
                for key in ("exp_avg", "exp_avg_sq"):
                    if key in st:
                        tensors[f"{v}.optim.{i}.{key}"] = st[key].detach().cpu().contiguous()
            for k, t in self.models[v].state_dict().items():
                tensors[f"{v}.model.{k}"] = t.detach().cpu().contiguous()
        tmp = self._state_path().with_suffix(".tmp")
        save_file(tensors, str(tmp))
        tmp.rename(self._state_path())
        rngs = {v: s.rng.bit_generator.state for v, s in self.sources.items()}
        state = {"step": self.step, "elapsed": self.elapsed, "rng": rngs, "args": vars(self.args)}
        self._state_path().with_suffix(".json").write_text(json.dumps(state, default=str))

    def resume(self) -> bool:
        from safetensors.torch import load_file

        if not self._state_path().with_suffix(".json").exists():
            return False
        state = json.loads(self._state_path().with_suffix(".json").read_text())
        tensors = load_file(str(self._state_path()))
        for v, model in self.models.items():
            pre = f"{v}.model."
            model.load_state_dict({k[len(pre) :]: t for k, t in tensors.items() if k.startswith(pre)})
            for i, p in enumerate(model.parameters()):
                if f"{v}.optim.{i}.exp_avg" in tensors:
                    self.optims[v].state[p] = {
                        "step": torch.tensor(float(state["step"])),
                        "exp_avg": tensors[f"{v}.optim.{i}.exp_avg"],
                        "exp_avg_sq": tensors[f"{v}.optim.{i}.exp_avg_sq"],
                    }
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
            lr = lr_at(self.step, a.steps, a.lr, a.warmup)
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


# --- command line -------------------------------------------------------------------------------------------


def parse_args(argv=None):
    p = argparse.ArgumentParser(prog="python -m core.evaluator", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train", help="train both evaluator variants on the train split")
    t.add_argument("--cache", type=Path, default=REPO / "cache" / "dataset")
    t.add_argument("--out", type=Path, default=REPO / "core" / "weights" / "evaluator")
    t.add_argument(
        "--work", type=Path, default=REPO / "runs" / "evaluator", help="optimiser state for --resume"
    )
    t.add_argument("--minutes", type=float, default=12.0, help="wall-clock budget of this invocation")
    t.add_argument("--steps", type=int, default=600, help="total steps (sets the cosine schedule)")
    t.add_argument("--batch-size", type=int, default=64)
    t.add_argument("--lr", type=float, default=5e-4)
    t.add_argument("--weight-decay", type=float, default=1e-2)
    t.add_argument("--warmup", type=int, default=50)
    t.add_argument("--save-minutes", type=float, default=3.0)
    t.add_argument("--log-every", type=int, default=10)
    t.add_argument("--accuracy-draws", type=int, default=5)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--threads", type=int, default=1, help="CPU threads for torch (the CPU is shared)")
    t.add_argument("--resume", action="store_true")
    a = sub.add_parser("accuracy", help="held-out retrieval accuracy of trained weights")
    a.add_argument("--cache", type=Path, default=REPO / "cache" / "dataset")
    a.add_argument("--weights", type=Path, default=REPO / "core" / "weights" / "evaluator")
    a.add_argument("--split", default="test")
    a.add_argument("--draws", type=int, default=10)
    a.add_argument("--seed", type=int, default=0)
    a.add_argument("--threads", type=int, default=1)
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    from .data.dataset import Cache

    torch.set_num_threads(max(1, args.threads))
    cache = Cache.load(args.cache)
    if args.command == "train":
        trainer = EvaluatorTrainer(cache, args)
        if args.resume and trainer.resume():
            print(f"resumed from step {trainer.step}", flush=True)
        trainer.run(log=lambda s: print(s, flush=True))
        return 0
    evaluators = load_evaluators(args.weights)
    acc = {args.split: held_out_accuracy(evaluators, cache, args.split, draws=args.draws, seed=args.seed)}
    print(format_accuracy(acc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
