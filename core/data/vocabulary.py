"""A dataset's vocabulary: its clips grouped into actions (core.vocabulary's entries).

Bandai-Namco clips group by their content label (styles from the style label); other clips by the
first clause of their first caption ("plays basketball and dribbles forward" -> "plays
basketball"); a synchronised pair gives its people's action and the pair's; synthetic pairs give
their arrangements ("two people face each other"). Only training clips count.
"""

from __future__ import annotations

import re

from .. import layout
from ..vocabulary import COMPARED, PAIR, PERSON, SHOWN, KnownAction, Vocabulary, motion_words
from .cache import Manifest
from .captions import ARRANGEMENTS, CONTENTS, WALK_OVER_TEXTS, _phrase

_CLAUSE = re.compile(r",| and | with | on | while ")
_ARRANGED = {k: v[0] for k, v in ARRANGEMENTS.items()} | {"walk_over": WALK_OVER_TEXTS}
# One-word actions of the labelled data: a free caption that starts with one ("walks slowly",
# "runs or jogs") is that action, not one of its own.
_ONE_WORD = {n for n in (_phrase(v[0]) for v in CONTENTS.values()) if " " not in n}


def action_name(caption: str) -> str:
    """The first clause of a caption's motion words: the name its clip is grouped under."""
    words = motion_words(caption)
    head = words.split(" ", 1)[0]
    if head in _ONE_WORD:
        return head
    return _CLAUSE.split(words, maxsplit=1)[0].strip() or words


def _spread(items: list[str], n: int) -> list[str]:
    """``n`` of ``items`` spread evenly over the list (all of them when there are fewer)."""
    items = list(dict.fromkeys(items))
    if len(items) <= n:
        return items
    return [items[round(i * (len(items) - 1) / (n - 1))] for i in range(n)]


class _Groups:
    def __init__(self):
        self.entries: dict[tuple[str, str], dict] = {}

    def add(self, name, kind, texts, frames, source, style=None):
        e = self.entries.setdefault(
            (name, kind),
            {"plain": [], "texts": [], "compare": [], "styles": [], "clips": 0, "frames": 0, "sources": []},
        )
        e["plain" if style in (None, "normal") else "texts"] += texts
        e["compare"] += [motion_words(t) for t in texts]
        if style and style != "normal" and style not in e["styles"]:
            e["styles"].append(style)
        if source not in e["sources"]:
            e["sources"].append(source)
        e["clips"] += 1
        e["frames"] += frames

    def vocabulary(self) -> Vocabulary:
        actions = []
        for (name, kind), e in self.entries.items():
            actions.append(
                KnownAction(
                    name=name,
                    phrasings=_spread(e["plain"], SHOWN) or _spread(e["texts"], SHOWN),
                    captions=_spread(e["compare"], COMPARED),
                    styles=e["styles"],
                    clips=e["clips"],
                    seconds=round(e["frames"] / layout.FPS, 1),
                    kind=kind,
                    source=", ".join(e["sources"]),
                )
            )
        actions.sort(key=lambda a: (a.kind != PERSON, -a.seconds))
        return Vocabulary(actions)


def from_manifest(manifest: Manifest, split: str = "train") -> Vocabulary:
    groups = _Groups()
    clips = manifest.by_id()
    for c in manifest.split(split):
        if c.content is not None:  # Bandai-Namco: the content label names the action
            name = _phrase(CONTENTS[c.content][0])
            style = c.id.split("_")[2] if c.id.count("_") >= 3 else None
            groups.add(name, PERSON, c.texts, c.frames, c.source, style)
        else:
            groups.add(action_name(c.texts[0]), PERSON, c.texts, c.frames, c.source)
        if c.is_pair:
            groups.add(action_name(c.partner_texts[0]), PERSON, c.partner_texts, c.frames, c.source)
            texts = c.interaction_texts or []
            groups.add(texts[0], PAIR, texts, c.frames, c.source)
    for p in manifest.synthetic_pairs:
        if p.split != split or p.arrangement not in _ARRANGED:
            continue
        a = clips.get(p.a)
        clauses = _ARRANGED[p.arrangement]
        clauses = [clauses] if isinstance(clauses, str) else list(clauses)
        frames = a.frames if a is not None else 0
        groups.add(clauses[0], PAIR, clauses, frames, "synthetic pairs")
    return groups.vocabulary()
