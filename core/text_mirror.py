"""The text of a left-right mirrored motion: left<->right and clockwise<->counterclockwise swapped.

Training mirrors clips together with their captions, and generation mirrors a prompt where it
mirrors a person, so both need the same swap; it lives here, apart from the caption grammar of the
dataset builder. One pass of one regular expression (the official code's chain of replacements
turns "counterclockwise" into "countercounterclockwise").
"""

from __future__ import annotations

import re

_MIRROR_RE = re.compile(
    r"(?P<keep>\ball right\b|\bright (?:away|now|here|there|in front|next to)\b)"
    r"|\b(?P<art>an? )?(?P<rot>counter-?clockwise|anti-?clockwise|clockwise)\b"
    r"|\b(?P<side>left|right)(?=(?:hand|handed|hander|ward|wards|most|foot|footed|arm|leg|side)?\b)",
    re.IGNORECASE,
)


def _match_case(src: str, word: str) -> str:
    if len(src) > 1 and src.isupper():
        return word.upper()
    if src[:1].isupper():
        return word[:1].upper() + word[1:]
    return word


def mirror_text(text: str) -> str:
    """The text of the left-right mirrored motion: left<->right (also 'left-hand', 'lefthand',
    'leftward'), clockwise<->counterclockwise (anticlockwise, counter-clockwise and anti-clockwise
    become clockwise), in one pass, on word boundaries, keeping capitalisation. Idioms where 'right'
    is not a side ('right away', 'right now', 'all right', ...) are left alone."""

    def swap(m: re.Match) -> str:
        src = m.group(0)
        if m.group("keep"):
            return src
        if m.group("rot"):
            rot = m.group("rot")
            new = _match_case(rot, "counterclockwise" if rot.lower() == "clockwise" else "clockwise")
            art = m.group("art")  # both new words start with a consonant: the article is 'a'
            return f"{_match_case(art, 'a')} {new}" if art else new
        return _match_case(src, "right" if src.lower() == "left" else "left")

    return _MIRROR_RE.sub(swap, text)
