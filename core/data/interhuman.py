"""Reader for the InterHuman dataset layout (reference §1.1), so a user who has it can train on it
(``python -m core.tools.data build --interhuman DIR``; ``core.data.sources.interhuman_source``).

Two layouts are accepted: FreeMotion's (split files in ``root/split/``) and InterGen's (split files
directly in ``root``). Under ``root``::

    motions_processed/**/person1/<id>.npy, .../person2/<id>.npy   [T, >=312] float, z-up, metres
    annots/**/<id>.txt                                           interaction texts, one per line
    separate_annots/**/text1/<id>.txt, .../text2/<id>.txt        per-person texts (FreeMotion only),
                                                                 line-aligned with annots

A clip is kept iff its id is in the split list and not in the ignore list. Unlike the official
loaders (which test ``"<id>\\n" in lines`` and so drop a last line without a newline) list lines
are stripped. Clips shorter than 15 frames are dropped, as in the official loaders.

``load_person`` returns plain numpy in y-up metres; the representation (core/motion.py) encodes it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..layout import MIN_CLIP_FRAMES, NUM_JOINTS

NUM_STORED_JOINTS = 62  # 22 body + 40 hand joints
POSITION_COLUMNS = slice(0, NUM_JOINTS * 3)  # 0..65
ROTATION_COLUMNS = slice(NUM_STORED_JOINTS * 3, NUM_STORED_JOINTS * 3 + (NUM_JOINTS - 1) * 6)  # 186..311
MIN_COLUMNS = ROTATION_COLUMNS.stop  # 312

# z-up -> y-up, a -90 degree rotation about x: x' = x, y' = z, z' = -y.
Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def load_person(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """One processed InterHuman person file -> (positions [T,22,3] y-up metres, rotations6d [T,21,6]).

    The rotations are the file's parent-relative 6D rotations of joints 1..21, unchanged (they do
    not depend on the world's up axis). Both are float32.
    """
    data = np.load(path)
    if data.ndim != 2 or data.shape[1] < MIN_COLUMNS:
        raise ValueError(f"{path}: expected a [T, >={MIN_COLUMNS}] array, got shape {data.shape}")
    data = data.astype(np.float32, copy=False)
    positions = data[:, POSITION_COLUMNS].reshape(-1, NUM_JOINTS, 3) @ Z_UP_TO_Y_UP.T.astype(np.float32)
    rotations = data[:, ROTATION_COLUMNS].reshape(-1, NUM_JOINTS - 1, 6).copy()
    return positions, rotations


def read_id_list(path: str | Path) -> set[str]:
    """Clip ids of a split file, one per line; lines are stripped, so the last needs no newline."""
    return {line.strip() for line in Path(path).read_text().splitlines() if line.strip()}


def read_texts(path: str | Path) -> list[str]:
    """Lines of a text file, stripped, with trailing empty lines dropped (inner ones are kept so
    that line i still matches line i of the aligned per-person files)."""
    lines = [line.strip() for line in Path(path).read_text(encoding="utf-8").splitlines()]
    while lines and not lines[-1]:
        lines.pop()
    return lines


@dataclass
class Person:
    positions: np.ndarray  # [T, 22, 3] y-up metres
    rotations: np.ndarray  # [T, 21, 6] local 6D rotations of joints 1..21


@dataclass
class InterHumanClip:
    id: str
    person1: Person
    person2: Person
    texts: list[str]  # interaction descriptions
    text1: list[str] | None  # person 1's descriptions, line-aligned with texts (FreeMotion only)
    text2: list[str] | None


@dataclass(frozen=True)
class ClipFiles:
    id: str
    person1: Path
    person2: Path
    annots: Path
    text1: Path | None
    text2: Path | None
    frames: int


def _swap_part(path: Path, old: str, new: str | None) -> Path:
    """The path with its directory component ``old`` replaced by ``new`` (dropped if None)."""
    parts = [p if p != old else new for p in path.parts]
    return Path(*[p for p in parts if p is not None])


def clip_texts(files: ClipFiles) -> tuple[list[str], list[str] | None, list[str] | None]:
    """(interaction texts, person 1's, person 2's) of a clip: lines empty in any of the files
    dropped; the per-person ones None when the clip has none or they are not line-aligned."""
    texts = read_texts(files.annots)
    text1 = read_texts(files.text1) if files.text1 else None
    text2 = read_texts(files.text2) if files.text2 else None
    if text1 is not None and not (len(text1) == len(text2) == len(texts)):
        text1 = text2 = None  # not line-aligned: per-person texts would pair with wrong lines
    keep = [i for i, t in enumerate(texts) if t and (text1 is None or (text1[i] and text2[i]))]
    texts = [texts[i] for i in keep]
    if text1 is not None:
        text1, text2 = [text1[i] for i in keep], [text2[i] for i in keep]
    return texts, text1, text2


class InterHumanIndex:
    """The clips of one split of an InterHuman root, as files; items load the arrays and texts.

    ``split`` is "train", "val" or "test" (any name with a ``<split>.txt`` list). ``layout`` is
    "freemotion" when ``root/split/<split>.txt`` exists, else "intergen" (``root/<split>.txt``).
    ``skipped`` maps each listed-but-dropped id to why it was dropped.
    """

    def __init__(self, root: str | Path, split: str = "train", min_frames: int = MIN_CLIP_FRAMES):
        self.root = Path(root)
        self.split = split
        if (self.root / "split" / f"{split}.txt").is_file():
            self.layout, list_dir = "freemotion", self.root / "split"
        elif (self.root / f"{split}.txt").is_file():
            self.layout, list_dir = "intergen", self.root
        else:
            raise FileNotFoundError(
                f"no split list {split}.txt in {self.root / 'split'} (FreeMotion layout) "
                f"or in {self.root} (InterGen layout)"
            )
        wanted = read_id_list(list_dir / f"{split}.txt")
        ignore_path = list_dir / "ignore_list.txt"
        ignored = read_id_list(ignore_path) if ignore_path.is_file() else set()
        motions = self.root / "motions_processed"
        if not motions.is_dir():
            raise FileNotFoundError(f"{motions} not found")

        self.skipped: dict[str, str] = {}
        self.clips: list[ClipFiles] = []
        for p1 in sorted(motions.rglob("*.npy")):
            rel = p1.relative_to(self.root)
            if "person1" not in rel.parts[:-1]:
                continue
            clip_id = p1.stem
            if clip_id not in wanted:
                continue
            if clip_id in ignored:
                self.skipped[clip_id] = "in ignore list"
                continue
            p2 = self.root / _swap_part(rel, "person1", "person2")
            annots = (
                self.root / _swap_part(_swap_part(rel, "person1", None), "motions_processed", "annots")
            ).with_suffix(".txt")
            sep = _swap_part(rel, "motions_processed", "separate_annots")
            t1 = (self.root / _swap_part(sep, "person1", "text1")).with_suffix(".txt")
            t2 = (self.root / _swap_part(sep, "person1", "text2")).with_suffix(".txt")
            if not p2.is_file():
                self.skipped[clip_id] = "no person2 file"
                continue
            if not annots.is_file():
                self.skipped[clip_id] = "no annots file"
                continue
            frames = min(np.load(p1, mmap_mode="r").shape[0], np.load(p2, mmap_mode="r").shape[0])
            if frames < min_frames:
                self.skipped[clip_id] = f"{frames} frames < {min_frames}"
                continue
            both = t1.is_file() and t2.is_file()
            self.clips.append(
                ClipFiles(clip_id, p1, p2, annots, t1 if both else None, t2 if both else None, int(frames))
            )
        found = {c.id for c in self.clips} | set(self.skipped)
        for clip_id in sorted(wanted - found):
            self.skipped[clip_id] = "ignored" if clip_id in ignored else "no motion file"
        self._by_id = {c.id: i for i, c in enumerate(self.clips)}

    @property
    def ids(self) -> list[str]:
        return [c.id for c in self.clips]

    def __len__(self) -> int:
        return len(self.clips)

    def __contains__(self, clip_id: str) -> bool:
        return clip_id in self._by_id

    def __getitem__(self, key: int | str) -> InterHumanClip:
        files = self.clips[self._by_id[key] if isinstance(key, str) else key]
        return self._load(files)

    def __iter__(self):
        for files in self.clips:
            yield self._load(files)

    @staticmethod
    def _load(files: ClipFiles) -> InterHumanClip:
        p1, p2 = load_person(files.person1), load_person(files.person2)
        n = min(p1[0].shape[0], p2[0].shape[0])  # both persons of a clip have the same length
        texts, text1, text2 = clip_texts(files)
        return InterHumanClip(
            files.id,
            Person(p1[0][:n], p1[1][:n]),
            Person(p2[0][:n], p2[1][:n]),
            texts,
            text1,
            text2,
        )
