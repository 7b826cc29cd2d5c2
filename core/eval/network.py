"""The contrastive text-motion evaluator in the style of InterCLIP (reference §5.1), sized for a CPU.

Every protocol metric (FID, R-precision, MM-Dist, Diversity, MultiModality) is computed on this
model's embeddings, so it is trained on the train split only (core.eval.training) and shipped with a
card that states its held-out retrieval accuracy. Two variants share one file:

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
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .. import layout, motion
from ..strict_config import strict_fields

FORMAT = "freemotion-evaluator"
VERSION = 1
PERSON_DIM = layout.CONTACTS.start  # 258: positions, velocities, rotations; contacts dropped
VARIANTS = ("single", "pair")
PERSONS = {"single": 1, "pair": 2}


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
        """Strict, as ModelConfig is: every field present and no other."""
        return cls(**strict_fields(cls, d, "evaluator config"))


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
        from ..text import get_encoder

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
                f"evaluator file not found: {p} (train it with `python -m core.tools.evaluator train`)"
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
