"""Training samples from the cache: random crops re-expressed in the crop's own canonical frame,
random mirroring, single people for stage 1 and (target, condition) pairs for stage 2."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from safetensors.numpy import load_file

from .. import layout, motion
from ..motion import recanonicalize, rigid  # noqa: F401 - the dataset API re-exports them
from ..rotations import y_rotation
from ..text_mirror import mirror_text


@dataclass
class Cache:
    features: np.ndarray
    normalizer: motion.Normalizer
    manifest: dict

    @classmethod
    def load(cls, path: Path) -> Cache:
        path = Path(path)
        if not (path / "manifest.json").exists():
            raise FileNotFoundError(
                f"no dataset cache at {path}: build it with `python -m core.tools.data build`"
            )
        tensors = load_file(str(path / "features.safetensors"))
        manifest = json.loads((path / "manifest.json").read_text())
        return cls(tensors["features"], motion.Normalizer(tensors["mean"], tensors["std"]), manifest)

    def clip(self, entry: dict, key: str = "start") -> np.ndarray:
        return self.features[entry[key] : entry[key] + entry["frames"]]

    def clips(self, split: str) -> list[dict]:
        return [c for c in self.manifest["clips"] if c["split"] == split]


def _crop(rng: np.random.Generator, frames: int, max_frames: int) -> slice:
    if frames <= max_frames:
        return slice(0, frames)
    s = int(rng.integers(0, frames - max_frames + 1))
    return slice(s, s + max_frames)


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
        max_frames: int = layout.MAX_FRAMES - 1,
        seed: int = 0,
        balance: float = 0.0,
    ):
        if not 0.0 <= balance <= 1.0:
            raise ValueError(f"balance {balance} must be in 0..1")
        self.cache, self.max_frames, self.split = cache, max_frames, split
        self.rng = np.random.default_rng(seed)
        self.items = []
        for c in cache.clips(split):
            self.items.append((c, "start", c["texts"]))
            if "partner_start" in c:
                self.items.append((c, "partner_start", c["partner_texts"]))
        self.mirror = split == "train"
        groups = [c.get("content", c.get("source")) for c, _, _ in self.items]
        counts = {g: groups.count(g) for g in set(groups)}
        w = np.array([counts[g] ** -balance for g in groups])
        self.weights = w / w.sum()

    def __len__(self) -> int:
        return len(self.items)

    def all_texts(self) -> list[str]:
        """Every caption a sample can carry (mirrored ones included), each once."""
        return _with_mirrored(t for _, _, texts in self.items for t in texts)

    def __getitem__(self, i: int) -> dict:
        entry, key, texts = self.items[i]
        feats = self.cache.clip(entry, key)[_crop(self.rng, entry["frames"], self.max_frames)]
        text = texts[int(self.rng.integers(len(texts)))]
        if self.mirror and self.rng.random() < 0.5:
            feats, text = motion.mirror_features(feats), mirror_text(text)
        (feats,) = recanonicalize(feats)
        return {"motion": feats, "text": text, "interaction": ""}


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
        max_frames: int = layout.MAX_FRAMES - 1,
        seed: int = 0,
        real_fraction: float = 0.5,
        use_synthetic: bool = True,
    ):
        self.cache, self.max_frames = cache, max_frames
        self.rng = np.random.default_rng(seed)
        self.real = [c for c in cache.clips(split) if "partner_start" in c]
        by_id = {c["id"]: c for c in cache.manifest["clips"]}
        self.synthetic = (
            [
                (p, by_id[p["a"]], by_id[p["b"]])
                for p in cache.manifest["synthetic_pairs"]
                if p["split"] == split
            ]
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
        keys = ("texts", "partner_texts", "interaction_texts")
        real = (t for c in self.real for k in keys for t in c.get(k, []))
        synthetic = (
            t for p, a, b in self.synthetic for t in (*p["interaction_texts"], *a["texts"], *b["texts"])
        )
        return _with_mirrored([*real, *synthetic])

    def _pick(self, texts: list[str]) -> str:
        return texts[int(self.rng.integers(len(texts)))] if texts else ""

    def _real(self) -> tuple[np.ndarray, np.ndarray, str, str, str]:
        c = self.real[int(self.rng.integers(len(self.real)))]
        window = _crop(self.rng, c["frames"], self.max_frames)
        a, b = self.cache.clip(c, "start")[window], self.cache.clip(c, "partner_start")[window]
        return (
            a,
            b,
            self._pick(c["texts"]),
            self._pick(c["partner_texts"]),
            self._pick(c["interaction_texts"]),
        )

    def _synthetic(self) -> tuple[np.ndarray, np.ndarray, str, str, str]:
        p, ca, cb = self.synthetic[int(self.rng.integers(len(self.synthetic)))]
        n = min(ca["frames"], cb["frames"], self.max_frames)
        a = self.cache.clip(ca)[_crop(self.rng, ca["frames"], n)]
        b = self.cache.clip(cb)[_crop(self.rng, cb["frames"], n)]
        (a,), (b,) = recanonicalize(a), recanonicalize(b)
        b = rigid(b, y_rotation(p["heading"]), np.array([p["offset"][0], 0.0, p["offset"][1]]))
        return a, b, self._pick(ca["texts"]), self._pick(cb["texts"]), self._pick(p["interaction_texts"])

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
