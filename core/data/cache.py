"""The dataset cache as it is read: every frame's features, the normaliser and a typed view of
``manifest.json``. The JSON's keys are the dataclasses' field names, in the order they are written;
a field that is None is a key the file leaves out, so ``from_json(d).to_json() == d``."""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
from safetensors.numpy import load_file

from .. import layout, motion
from ..rotations import y_rotation


def _read(cls, d: dict, what: str, required: tuple[str, ...]):
    """``cls(**d)`` with unknown and missing keys named in a ValueError."""
    names = {f.name for f in fields(cls)}
    missing, unknown = sorted(set(required) - set(d)), sorted(set(d) - names)
    if missing or unknown:
        raise ValueError(f"{what} does not match: missing {missing}, unknown {unknown}")
    return cls(**d)


def _written(obj) -> dict:
    return {f.name: v for f in fields(obj) if (v := getattr(obj, f.name)) is not None}


@dataclass(kw_only=True)
class ClipEntry:
    """One stored clip: ``frames`` feature rows from ``start`` (and, for a real pair, the partner's
    as many rows from ``partner_start``), its captions and where it came from. ``split`` is None
    only while the builder has not assigned it."""

    id: str
    source: str | None = None
    file: str | None = None
    start: int
    frames: int
    texts: list[str]
    licence: str | None = None
    synthetic: bool | None = None
    digest: str | None = None  # identical motions share it (and a split)
    content: str | None = None  # the Bandai-Namco action
    partner_start: int | None = None
    partner_texts: list[str] | None = None
    interaction_texts: list[str] | None = None
    split: str | None = None

    @property
    def is_pair(self) -> bool:
        return self.partner_start is not None

    @property
    def group(self) -> str | None:
        """What the stage-1 balance counts clips by: the action, else the source."""
        return self.content if self.content is not None else self.source

    @classmethod
    def from_json(cls, d: dict) -> ClipEntry:
        return _read(cls, d, "manifest clip", ("id", "start", "frames", "texts"))

    def to_json(self) -> dict:
        return _written(self)


WALK_OVER = "walk_over"  # the arrangement of a pair whose person b walks up to person a


@dataclass(kw_only=True)
class SyntheticPair:
    """Two single-person clips ``a`` and ``b`` (ids) trained as a pair: ``b`` turned by ``heading``
    (radians about Y) and moved by ``offset`` (x, z metres) in ``a``'s canonical frame."""

    a: str
    b: str
    split: str
    arrangement: str | None = None
    offset: list[float]
    heading: float
    interaction_texts: list[str] = field(default_factory=list)
    # Person b's own captions where the arrangement changes what b does ("walks over to them"),
    # else None: b's clip's captions.
    texts_b: list[str] | None = None
    synthetic: bool | None = None

    @property
    def key(self) -> str:
        return f"{self.a}+{self.b}"

    def place(self, features: np.ndarray) -> np.ndarray:
        """Person ``b``'s features [T, 262], in its own canonical frame, placed beside ``a``. A
        walk-over pair's ``offset`` is where b's walk ends (in front of a) and ``heading`` the
        bearing from there to where it starts, so its placement depends on the crop."""
        offset = np.array([self.offset[0], 0.0, self.offset[1]])
        if self.arrangement != WALK_OVER:
            return motion.rigid(features, y_rotation(self.heading), offset)
        end = features[-1, layout.POSITIONS][[0, 2]]  # the pelvis's last ground point
        length = float(np.hypot(*end))
        start = offset + length * np.array([np.sin(self.heading), 0.0, np.cos(self.heading)])
        turn = np.arctan2(-np.sin(self.heading), -np.cos(self.heading)) - np.arctan2(end[0], end[1])
        return motion.rigid(features, y_rotation(turn), start)

    @classmethod
    def from_json(cls, d: dict) -> SyntheticPair:
        return _read(cls, d, "manifest synthetic pair", ("a", "b", "split", "offset", "heading"))

    def to_json(self) -> dict:
        return _written(self)


@dataclass(kw_only=True)
class Manifest:
    """``manifest.json``: the clips, the synthetic pairs and what the build recorded about them."""

    version: int | None = None
    fps: int | None = None
    clips: list[ClipEntry]
    synthetic_pairs: list[SyntheticPair] = field(default_factory=list)
    failures: dict[str, str] | None = None  # clip id -> why it was left out
    warnings: dict[str, str] | None = None  # clip id -> why it is suspect
    licences: list[str] | None = None
    build_seconds: float | None = None
    statistics: dict | None = None

    def split(self, split: str) -> list[ClipEntry]:
        return [c for c in self.clips if c.split == split]

    def by_id(self) -> dict[str, ClipEntry]:
        return {c.id: c for c in self.clips}

    @classmethod
    def from_json(cls, d: dict) -> Manifest:
        d = {
            **d,
            "clips": [ClipEntry.from_json(c) for c in d.get("clips", [])],
            "synthetic_pairs": [SyntheticPair.from_json(p) for p in d.get("synthetic_pairs", [])],
        }
        return _read(cls, d, "manifest", ("clips",))

    def to_json(self) -> dict:
        d = _written(self)
        d["clips"] = [c.to_json() for c in self.clips]
        d["synthetic_pairs"] = [p.to_json() for p in self.synthetic_pairs]
        return d

    @classmethod
    def load(cls, path: Path) -> Manifest:
        return cls.from_json(json.loads(Path(path).read_text()))

    def save(self, path: Path, indent: int | None = None) -> None:
        Path(path).write_text(json.dumps(self.to_json(), indent=indent))


@dataclass
class Cache:
    features: np.ndarray
    normalizer: motion.Normalizer
    manifest: Manifest

    @classmethod
    def load(cls, path: Path) -> Cache:
        path = Path(path)
        if not (path / "manifest.json").exists():
            raise FileNotFoundError(
                f"no dataset cache at {path}: build it with `python -m core.tools.data build`"
            )
        tensors = load_file(str(path / "features.safetensors"))
        manifest = Manifest.load(path / "manifest.json")
        return cls(tensors["features"], motion.Normalizer(tensors["mean"], tensors["std"]), manifest)

    def clip(self, entry: ClipEntry, partner: bool = False) -> np.ndarray:
        """The features [frames, 262] of a clip's person (its pair partner's with ``partner``)."""
        start = entry.partner_start if partner else entry.start
        return self.features[start : start + entry.frames]

    def clips(self, split: str) -> list[ClipEntry]:
        return self.manifest.split(split)
