"""Training samples from the cache: random crops re-expressed in the crop's own canonical frame,
random mirroring, single people for stage 1 and (target, condition) pairs for stage 2."""

from __future__ import annotations

import numpy as np

from .. import layout, motion
from ..motion import recanonicalize
from ..text_mirror import mirror_text
from .cache import Cache
from .sampling import MAX_FEATURE_FRAMES, crop, pick, real_pair, synthetic_pair


class SingleMotionDataset:
    """Stage 1: every person of the split on its own (pair partners too), with its own text.

    ``weights`` (sums to 1) is how often a trainer draws each item: an action that has n clips is
    drawn in proportion to n^(1 - balance) instead of n. The Bandai-Namco contents range from 436
    clips (raising a hand) to a single one (kick), so uniform draws would show a bow 0.5 % of the
    time and the kick 0.04 %; ``balance`` 0.5 gives them about 1.6 % and 0.4 %.
    """

    def __init__(
        self,
        cache: Cache,
        split: str = "train",
        max_frames: int = MAX_FEATURE_FRAMES,
        seed: int = 0,
        balance: float = 0.0,
        from_start: float = 0.0,
    ):
        if not 0.0 <= balance <= 1.0:
            raise ValueError(f"balance {balance} must be in 0..1")
        if not 0.0 <= from_start <= 1.0:
            raise ValueError(f"from_start {from_start} must be in 0..1")
        self.cache, self.max_frames, self.split = cache, max_frames, split
        self.from_start = from_start  # share of crops that start at the clip's first frame
        self.rng = np.random.default_rng(seed)
        self.items = []
        for c in cache.clips(split):
            self.items.append((c, False, c.texts))
            if c.is_pair:
                self.items.append((c, True, c.partner_texts))
        self.mirror = split == "train"
        groups = [c.group for c, _, _ in self.items]
        counts = {g: groups.count(g) for g in set(groups)}
        w = np.array([counts[g] ** -balance for g in groups])
        self.weights = w / w.sum()

    def __len__(self) -> int:
        return len(self.items)

    def all_texts(self) -> list[str]:
        """Every caption a sample can carry (mirrored ones included), each once."""
        return _with_mirrored(t for _, _, texts in self.items for t in texts)

    def __getitem__(self, i: int) -> dict:
        entry, partner, texts = self.items[i]
        window = crop(self.rng, entry.frames, self.max_frames, self.from_start)
        feats = self.cache.clip(entry, partner)[window]
        text = texts[int(self.rng.integers(len(texts)))]
        if self.mirror and self.rng.random() < 0.5:
            feats, text = motion.mirror_features(feats), mirror_text(text)
        (feats,) = recanonicalize(feats)
        return {"motion": feats, "text": text, "interaction": ""}


OWN_TEXTS_ONLY = 0.25  # of the samples of a pair with texts of its own: no interaction text


class PairMotionDataset:
    """Stage 2: a target person and one condition person in a shared frame.

    Real synchronised pairs and synthetic pairs (two real clips placed relative to each other,
    labelled ``synthetic``); ``real_fraction`` of the samples come from real pairs when both exist.
    The reference frame is one of the two people at random, and so is which one is the target.
    """

    def __init__(
        self,
        cache: Cache,
        split: str = "train",
        max_frames: int = MAX_FEATURE_FRAMES,
        seed: int = 0,
        real_fraction: float = 0.5,
        use_synthetic: bool = True,
    ):
        self.cache, self.max_frames = cache, max_frames
        self.rng = np.random.default_rng(seed)
        self.real = [c for c in cache.clips(split) if c.is_pair]
        by_id = cache.manifest.by_id()
        self.synthetic = (
            [(p, by_id[p.a], by_id[p.b]) for p in cache.manifest.synthetic_pairs if p.split == split]
            if use_synthetic
            else []
        )
        self.real_fraction = real_fraction if self.real and self.synthetic else float(bool(self.real))
        self.mirror = split == "train"
        if not self.real and not self.synthetic:
            raise ValueError(f"no pairs in split {split!r}")

    def __len__(self) -> int:
        return len(self.real) * 50 + len(self.synthetic)

    def all_texts(self) -> list[str]:
        """Every caption and interaction text a sample can carry (mirrored ones included), each once."""
        real = (t for c in self.real for t in (*c.texts, *c.partner_texts, *(c.interaction_texts or [])))
        synthetic = (
            t for p, a, b in self.synthetic for t in (*p.interaction_texts, *a.texts, *(p.texts_b or b.texts))
        )
        return _with_mirrored([*real, *synthetic])

    def _real(self) -> tuple[np.ndarray, np.ndarray, str, str, str]:
        rng = self.rng
        c = self.real[int(rng.integers(len(self.real)))]
        a, b = real_pair(self.cache, c, rng, self.max_frames)
        return a, b, pick(rng, c.texts), pick(rng, c.partner_texts), pick(rng, c.interaction_texts)

    def _synthetic(self) -> tuple[np.ndarray, np.ndarray, str, str, str]:
        rng = self.rng
        p, ca, cb = self.synthetic[int(rng.integers(len(self.synthetic)))]
        a, b = synthetic_pair(self.cache, p, ca, cb, min(ca.frames, cb.frames, self.max_frames), rng)
        inter = pick(rng, p.interaction_texts)
        if p.texts_b and rng.random() < OWN_TEXTS_ONLY:
            inter = ""  # b's own caption says what happens ("walks over to them"), as users type it
        return a, b, pick(rng, ca.texts), pick(rng, p.texts_b or cb.texts), inter

    def __getitem__(self, i: int) -> dict:
        a, b, text_a, text_b, inter = (
            self._real() if self.rng.random() < self.real_fraction else self._synthetic()
        )
        if self.mirror and self.rng.random() < 0.5:
            a, b = motion.mirror_features(a), motion.mirror_features(b)
            text_a, text_b, inter = (mirror_text(t) for t in (text_a, text_b, inter))
        if self.rng.random() < 0.5:  # which person defines the frame
            a, b = recanonicalize(a, b)
        else:
            b, a = recanonicalize(b, a)
        if self.rng.random() < 0.5:  # which person is generated
            a, b, text_a, text_b = b, a, text_b, text_a
        return {"motion": a, "cond": b, "text": text_a, "interaction": inter}


def _with_mirrored(texts) -> list[str]:
    texts = list(dict.fromkeys(t for t in texts if t))
    return list(dict.fromkeys([*texts, *(mirror_text(t) for t in texts)]))


def collate(samples: list[dict], normalizer: motion.Normalizer) -> dict:
    """Pad to the longest sample; normalise; keep texts as strings (the trainer embeds them)."""
    import torch

    T = max(len(s["motion"]) for s in samples)
    B = len(samples)
    out = {"motion": np.zeros((B, T, layout.FEATURE_DIM), np.float32), "mask": np.zeros((B, T), bool)}
    has_cond = "cond" in samples[0]
    if has_cond:
        out["cond"] = np.zeros((B, 1, T, layout.FEATURE_DIM), np.float32)
        out["cond_mask"] = np.zeros((B, 1, T), bool)
    has_hint = "hint_mask" in samples[0]  # stage 3: controlled coordinates [T, 66], False on padding
    if has_hint:
        out["hint_mask"] = np.zeros((B, T, samples[0]["hint_mask"].shape[-1]), bool)
    for i, s in enumerate(samples):
        n = len(s["motion"])
        out["motion"][i, :n] = normalizer.normalize(s["motion"])
        out["mask"][i, :n] = True
        if has_cond:
            out["cond"][i, 0, :n] = normalizer.normalize(s["cond"])
            out["cond_mask"][i, 0, :n] = True
        if has_hint:
            out["hint_mask"][i, :n] = s["hint_mask"]
    batch = {k: torch.from_numpy(v) for k, v in out.items()}
    batch["texts"] = [s["text"] for s in samples]
    batch["interactions"] = [s["interaction"] for s in samples]
    return batch
