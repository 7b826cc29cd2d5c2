"""A studio's motion library as teaching material: files, the captions their names give, and
what could not be used and why.

Layout, as studios keep them: ``LIBRARY/<action>/<take>.bvh`` (or files straight in ``LIBRARY``),
names such as ``Jump_Forward_03.bvh`` or ``karate_07.bvh``. Captions come from the folder and file
names (CamelCase, underscores and digits split off; "a person jumps forward", "someone does a
forward jump") or from a sidecar beside the files: ``captions.csv`` (columns ``file,caption``,
several rows per file allowed) or ``captions.json`` (``{"file name": "caption" or [captions]}``).
Two-person takes (``<action>/A/<take>.bvh`` with ``<action>/B/<take>.bvh``) are read as pairs.
A ``joint_map.json`` in the library (core.joint_maps.load_json) maps a skeleton no preset knows.
FBX files are read through a ``convert`` callable (the add-on's, with Blender's importer).

Nothing is ever written into the library.
"""

from __future__ import annotations

import csv
import json
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import joint_maps, layout, motion
from .bvh import BVHError
from .data import captions
from .data.build import implausible_speed, load_positions
from .data.captions import _third_person, plural_verb_phrase
from .scene import InvalidInput
from .vocabulary import motion_words

SUFFIXES = (".bvh", ".bvh.gz", ".fbx")
MIN_SECONDS = 1.0  # a clip shorter than this teaches no action
REST_JUMP = 0.25  # m a joint moves from frame 0 to 1: a rest pose (T-pose) prepended, dropped
PAIR_FOLDERS = ("A", "B")
# Verbs a take's name may start with: the captions' own (core.data.captions), and motions a studio
# names that its data does not describe.
_VERBS = captions.VERBS | frozenset(
    [
        "aim",
        "applaud",
        "block",
        "bounce",
        "call",
        "celebrate",
        "cheer",
        "dig",
        "dodge",
        "duck",
        "fire",
        "fly",
        "idle",
        "lunge",
        "nod",
        "paint",
        "pour",
        "reload",
        "search",
        "slash",
        "spar",
        "stab",
        "talk",
        "twirl",
        "vault",
        "wrestle",
    ]
)


@dataclass
class LibraryClip:
    """One take: its action, captions, positions [T, 22, 3] (30 fps, metres) and, for a
    two-person take, the partner's positions and the pair's captions."""

    file: Path
    action: str
    texts: list[str]
    positions: np.ndarray
    partner: np.ndarray | None = None
    interaction_texts: list[str] = field(default_factory=list)

    @property
    def seconds(self) -> float:
        return len(self.positions) / layout.FPS


@dataclass
class Library:
    root: Path
    clips: list[LibraryClip]
    skipped: dict[str, str]  # file (relative) -> why it was not used
    warnings: dict[str, str]  # file (relative) -> what is suspect about it

    def actions(self) -> dict[str, list[LibraryClip]]:
        out: dict[str, list[LibraryClip]] = {}
        for c in self.clips:
            out.setdefault(c.action, []).append(c)
        return out

    def messages(self) -> list[str]:
        return [f"{k}: skipped, {v}" for k, v in self.skipped.items()] + [
            f"{k}: {v}" for k, v in self.warnings.items()
        ]


# --- names into captions ---------------------------------------------------------------------


def words_of(name: str) -> list[str]:
    """'Jump_Forward_03' -> ['jump', 'forward']; 'karate07' -> ['karate']; 'sitDown' -> ['sit', 'down']."""
    name = re.sub(r"\.(bvh|fbx)(\.gz)?$", "", name, flags=re.IGNORECASE)
    name = re.sub(r"([a-z])([A-Z])", r"\1 \2", name)
    name = re.sub(r"([A-Z]+)([A-Z][a-z])", r"\1 \2", name)
    words = re.split(r"[^A-Za-z]+", name)
    return [w.lower() for w in words if w and not re.fullmatch(r"(take|tk|v|var|clip|mocap)", w.lower())]


def _gerund(verb: str) -> str:
    if verb.endswith("ie"):
        return verb[:-2] + "ying"
    if verb.endswith("e") and not verb.endswith(("ee", "ye")):
        return verb[:-1] + "ing"
    if re.fullmatch(r"[^aeiou]*[aeiou][bdgmnprt]", verb) and len(verb) <= 4:
        return verb + verb[-1] + "ing"
    return verb + "ing"


def phrasings(words: list[str]) -> list[str]:
    """Several prompts for an action named by ``words``: a verb first is conjugated ("jump
    forward" -> "a person jumps forward", "someone does a forward jump"); a noun is done
    ("karate" -> "a person does karate", "someone practises karate")."""
    if not words:
        return []
    first, rest = words[0], " ".join(words[1:])
    if first in _VERBS:
        vp = f"{_third_person(first)} {rest}".strip()
        out = [f"a person {vp}", f"someone {vp}", f"a person is {_gerund(first)} {rest}".strip()]
        if rest:
            out.append(f"someone does a {rest} {first}")
        else:
            out.append(f"a person does a {first}")
        return out
    phrase = " ".join(words)
    return [f"a person does {phrase}", f"someone practises {phrase}", f"a person performing {phrase}", phrase]


def _sidecar(folder: Path) -> dict[str, list[str]]:
    """Captions by file name from ``captions.csv`` / ``captions.json`` in ``folder``."""
    out: dict[str, list[str]] = {}
    csv_path, json_path = folder / "captions.csv", folder / "captions.json"
    if csv_path.is_file():
        try:
            with csv_path.open(newline="", encoding="utf-8") as f:
                for row in csv.DictReader(f):
                    if row.get("file") and (row.get("caption") or "").strip():
                        out.setdefault(row["file"].strip(), []).append(row["caption"].strip())
        except (OSError, csv.Error, UnicodeDecodeError) as exc:
            raise InvalidInput(
                f"{csv_path}: cannot read it as CSV with columns file,caption ({exc})"
            ) from exc
    if json_path.is_file():
        try:
            data = json.loads(json_path.read_text(encoding="utf-8"))
            if not isinstance(data, dict):
                raise ValueError("not an object of file name -> caption(s)")
            for k, v in data.items():
                texts = [v] if isinstance(v, str) else list(v)
                out.setdefault(str(k), []).extend(str(t).strip() for t in texts if str(t).strip())
        except (OSError, ValueError, TypeError) as exc:
            raise InvalidInput(f"{json_path}: {exc}") from exc
    return out


def _lookup(table: dict[str, list[str]], path: Path) -> list[str]:
    stem = re.sub(r"\.(bvh|fbx)(\.gz)?$", "", path.name, flags=re.IGNORECASE)
    return table.get(path.name) or table.get(stem) or []


# --- reading -----------------------------------------------------------------------------------


def _files(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*") if p.is_file() and p.name.lower().endswith(SUFFIXES))


def _positions(path: Path, joint_map, convert, tmp: Path | None) -> np.ndarray:
    if path.name.lower().endswith(".fbx"):
        if convert is None:
            raise InvalidInput("an FBX file is read only inside Blender (its importer); export it as BVH")
        path = convert(path, tmp)
    pos = load_positions(path, 0, joint_map)
    if len(pos) > 2 and np.linalg.norm(pos[1] - pos[0], axis=-1).max() > REST_JUMP:
        pos = pos[1:]  # a rest pose before the take (CMU's T-pose, many exporters' bind pose)
    return pos


def read_library(
    root,
    convert: Callable[[Path, Path], Path] | None = None,
    tmp: Path | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Library:
    """Every usable take under ``root``; files that cannot be used are listed with the reason.
    Raises InvalidInput when the folder is missing or nothing in it is usable."""
    root = Path(root)
    if not root.is_dir():
        raise InvalidInput(f"the library folder {root} does not exist")
    files = _files(root)
    if not files:
        raise InvalidInput(f"the library folder {root} holds no .bvh, .bvh.gz or .fbx file")
    joint_map = None
    if (root / "joint_map.json").is_file():
        joint_map = joint_maps.load_json(root / "joint_map.json")
    sidecars = {root: _sidecar(root)}  # each folder's captions, read once
    captions = sidecars[root]
    clips, skipped, warnings = [], {}, {}
    partners: dict[tuple[Path, str], np.ndarray] = {}
    for i, path in enumerate(files):
        rel = str(path.relative_to(root))
        if progress:
            progress(i + 1, len(files))
        folder = path.parent
        pair_role = folder.name if folder.name in PAIR_FOLDERS and folder != root else None
        action_dir = folder.parent if pair_role else folder
        try:
            pos = _positions(path, joint_map, convert, tmp)
        except joint_maps.JointMapError as exc:
            skipped[rel] = (
                f"its skeleton is not one the joint maps know ({_first_lines(exc)}); put a joint_map.json "
                "in the library (see core.joint_maps.load_json) to map its joints"
            )
            continue
        except (BVHError, ValueError, OSError, UnicodeDecodeError, EOFError) as exc:
            skipped[rel] = f"cannot be read ({_first_lines(exc)})"
            continue
        if len(pos) < MIN_SECONDS * layout.FPS:
            skipped[rel] = (
                f"too short ({len(pos) / layout.FPS:.2f} s; at least {MIN_SECONDS:.0f} s is needed)"
            )
            continue
        why = implausible_speed(pos)
        if why:
            warnings[rel] = why
        if pair_role == "B":
            partners[(action_dir, path.name)] = pos
            continue
        name_words = words_of(path.name)
        folder_words = words_of(action_dir.name) if action_dir != root else []
        action_words = folder_words or name_words
        texts = _lookup(captions, path)
        if not texts and action_dir != root:
            if action_dir not in sidecars:
                sidecars[action_dir] = _sidecar(action_dir)
            texts = _lookup(sidecars[action_dir], path)
        if not texts:
            texts = phrasings(action_words)
            extra = [w for w in name_words if w not in folder_words]
            if folder_words and extra:  # "Dribble/Dribble_Backward_02": the take says more
                if folder_words[0] in _VERBS:  # "a person dribbles backward"
                    texts = phrasings(folder_words + extra) + texts[:2]
                else:  # "a person does swordplay, lunge left"
                    texts = [f"{t}, {' '.join(extra)}" for t in texts[:2]] + texts
        if not texts:
            skipped[rel] = "its folder and file names hold no words to caption it; add a captions.csv"
            continue
        action = " ".join(action_words) if action_words else texts[0]
        clips.append(LibraryClip(path, action, list(dict.fromkeys(texts)), pos))
    for c in clips:  # a take in A/ with its partner of the same name in B/
        key = (c.file.parent.parent, c.file.name) if c.file.parent.name == "A" else None
        if key and key in partners:
            other = partners.pop(key)
            n = min(len(c.positions), len(other))
            c.positions, c.partner = c.positions[:n], other[:n]
            c.interaction_texts = [f"two people {plural_verb_phrase(motion_words(c.texts[0]))}"]
            c.interaction_texts += [f"{t} with another person" for t in c.texts[:2]]
    for (folder, name), _ in partners.items():
        skipped[str((folder / "B" / name).relative_to(root))] = (
            "a B/ take without its A/ take of the same name"
        )
    if not clips:
        reasons = "; ".join(f"{k}: {v}" for k, v in list(skipped.items())[:5])
        raise InvalidInput(f"nothing in {root} could be used ({reasons})")
    return Library(root, clips, skipped, warnings)


def features(clip: LibraryClip) -> tuple[np.ndarray, np.ndarray | None]:
    """The take's 262-d features in its own canonical frame (a pair in its first person's)."""
    if clip.partner is None:
        return motion.encode(clip.positions)[0], None
    lead, follow = motion.encode_pair(clip.positions, clip.partner)[:2]
    return lead, follow


def _first_lines(exc: BaseException, lines: int = 2) -> str:
    text = str(exc).strip().splitlines()
    return " ".join(t.strip() for t in text[:lines])
