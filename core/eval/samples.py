"""Evaluation clips drawn from the dataset cache: the evaluator's samples (one person or a pair, a
random crop, caption, mirroring and person order) and the control report's held-out people and pair
with their real pelvis paths. Every crop is re-expressed in its first person's canonical frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import generate, motion
from ..data.cache import Cache, ClipEntry
from ..data.sampling import MAX_FEATURE_FRAMES, crop, pick, real_pair, synthetic_pair
from ..motion import recanonicalize
from ..text_mirror import mirror_text


def select(n_items: int, limit: int | None, seed: int, always: int = 0) -> list[int]:
    """Item indices to evaluate: the first ``always`` (the real pairs) and then a seeded random
    choice of the rest, ``limit`` in all (None: every item); the same for every replication."""
    rest = np.random.default_rng(seed).permutation(np.arange(always, n_items)).tolist()
    chosen = list(range(min(always, n_items))) + rest
    return chosen if limit is None else chosen[:limit]


# --- the evaluator's samples ---------------------------------------------------------------------------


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
        cache: Cache,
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
            self.items = [(c, False, c.texts) for c in clips]
            self.items += [(c, True, c.partner_texts) for c in clips if c.is_pair]
            self.items = [it for it in self.items if it[2]]
            self.real, self.synthetic = [], []
            if not self.items:
                raise ValueError(f"no captioned clips in split {split!r}")
        elif persons == 2:
            by_id = cache.manifest.by_id()
            self.real = [c for c in clips if c.is_pair and c.interaction_texts]
            self.synthetic = [
                (p, by_id[p.a], by_id[p.b])
                for p in cache.manifest.synthetic_pairs
                if p.split == split and p.interaction_texts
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
        rng = self.rng
        if self.persons == 1:
            entry, partner, texts = self.items[index]
            people = [self.cache.clip(entry, partner)[crop(rng, entry.frames, self.max_frames)]]
            person_texts, captions, inter = [texts], texts, []
            name = entry.id + ("/partner" if partner else "")
        else:
            kind, i = self.items[index]
            if kind == "real":
                c = self.real[i]
                people = list(real_pair(self.cache, c, rng, self.max_frames))
                person_texts, inter, name = [c.texts, c.partner_texts], c.interaction_texts, c.id
            else:
                p, ca, cb = self.synthetic[i]
                n = min(ca.frames, cb.frames, self.max_frames)
                people = list(synthetic_pair(self.cache, p, ca, cb, n, rng))
                person_texts, inter, name = [ca.texts, cb.texts], p.interaction_texts, p.key
            captions = inter
        if self.mirror and rng.random() < 0.5:
            people = [motion.mirror_features(f) for f in people]
            person_texts = [[mirror_text(t) for t in ts] for ts in person_texts]
            captions = [mirror_text(t) for t in captions]
            inter = [mirror_text(t) for t in inter]
        chosen = [pick(rng, ts) for ts in person_texts]
        if self.persons == 1:
            (feats,) = recanonicalize(people[0])
            return Sample(feats[:, None], chosen[0], frozenset(captions), tuple(chosen), "", name)
        if rng.random() < 0.5:  # which person defines the frame
            people = recanonicalize(people[0], people[1])
        else:
            people = recanonicalize(people[1], people[0])[::-1]
        if rng.random() < 0.5:  # person order (the protocol's swap)
            people, chosen = people[::-1], chosen[::-1]
        interaction = pick(rng, list(inter))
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


# --- the control report's held-out people and pair ---------------------------------------------------


@dataclass
class Clip:
    """One test person: features [T, 262] in the crop's canonical frame, its first caption, and the
    real pelvis ground path [T, 2] (x, z) that becomes the control target."""

    key: str
    text: str
    features: np.ndarray
    path: np.ndarray

    @property
    def frames(self) -> int:
        return len(self.features)


@dataclass
class Pair:
    """Two people in person 1's canonical frame, with their captions and real pelvis paths."""

    key: str
    texts: tuple[str, str]
    interaction: str
    features: tuple[np.ndarray, np.ndarray]
    paths: tuple[np.ndarray, np.ndarray]
    real: bool

    @property
    def frames(self) -> int:
        return len(self.features[0])


def pelvis_path(features: np.ndarray) -> np.ndarray:
    """The pelvis ground path [T, 2] (x, z) of features [T, 262]."""
    return motion.positions_from_features(features)[:, 0][:, [0, 2]].astype(np.float64)


def single_people(cache: Cache, split: str) -> list[ClipEntry]:
    """The clips of ``split`` with one captioned person (no pair members) long enough to generate."""
    return [c for c in _captioned_singles(cache, split) if c.frames >= generate.MIN_FRAMES]


def _captioned_singles(cache: Cache, split: str) -> list[ClipEntry]:
    return [c for c in cache.clips(split) if not c.is_pair and c.texts]


def held_out_clips(
    cache: Cache, split: str, limit: int | None, seed: int, max_frames: int = MAX_FEATURE_FRAMES
) -> tuple[list[Clip], int]:
    """(clips, number skipped as shorter than generate() accepts): single-person clips of ``split``
    (no pair members), a seeded choice of ``limit`` of them, each a seeded crop of at most
    ``max_frames`` frames re-expressed in its own canonical frame."""
    usable = single_people(cache, split)
    rng = np.random.default_rng(seed)
    clips = []
    for i in select(len(usable), limit, seed):
        c = usable[i]
        (feats,) = recanonicalize(cache.clip(c)[crop(rng, c.frames, max_frames)])
        clips.append(Clip(c.id, c.texts[0], feats, pelvis_path(feats)))
    return clips, len(_captioned_singles(cache, split)) - len(usable)


def held_out_pair(cache: Cache, split: str, seed: int, max_frames: int = MAX_FEATURE_FRAMES) -> Pair | None:
    """The split's first real pair (the salsa test pair), else its first synthetic pair, in person
    1's canonical frame; None when the split has neither."""
    rng = np.random.default_rng(seed)
    real = [c for c in cache.clips(split) if c.is_pair and c.frames >= generate.MIN_FRAMES]
    if real:
        c = real[0]
        a, b = recanonicalize(*real_pair(cache, c, rng, max_frames))
        inter = (c.interaction_texts or [""])[0]
        texts = (c.texts[0], c.partner_texts[0])
        return Pair(c.id, texts, inter, (a, b), (pelvis_path(a), pelvis_path(b)), True)
    by_id = cache.manifest.by_id()
    for p in cache.manifest.synthetic_pairs:
        if p.split != split:
            continue
        ca, cb = by_id[p.a], by_id[p.b]
        n = min(ca.frames, cb.frames, max_frames)
        if n < generate.MIN_FRAMES:
            continue
        a, b = recanonicalize(*synthetic_pair(cache, p, ca, cb, n, rng))
        inter = (p.interaction_texts or [""])[0]
        texts = (ca.texts[0], cb.texts[0])
        return Pair(p.key, texts, inter, (a, b), (pelvis_path(a), pelvis_path(b)), False)
    return None
