"""People whose text says they are together stay within reach of someone.

The interaction module keeps a salsa follower near its lead only loosely: it learnt partner
dances from twelve real pairs, and over a 10 s dance a follower wandered 2-3 m off in some seeds
(the real pairs: 0.73-1.16 m apart on average). Where a person's own text or the scene's says
they are together ("dance salsa together", "with their partner", "hand in hand"), the sampler's
personal-space guidance also pulls them back toward the nearest earlier person once they are
farther than ``REACH`` (core.model.control.Spacing): the same smooth whole-body drift, in the
last steps, as the push that keeps people apart.
"""

from __future__ import annotations

import re

REACH = 1.5  # metres between pelvises on the ground (real salsa pairs pass it on 5-20 % of frames)
_TOGETHER = re.compile(
    r"\b(?:together|partners?|hand[\s-]in[\s-]hand|hold(?:s|ing)?\s+hands|hug(?:s|ging)?"
    r"|embrac(?:e|es|ing))\b",
    re.IGNORECASE,
)
# "claps their hands together", "jumps with feet together": one person's body, not people; and
# "dances without a partner", "alone".
_NOT_TOGETHER = re.compile(
    r"\b(?:(?:hands|palms|feet|legs|knees|arms|heels)\s+together"
    r"|without\s+(?:a|an|any|their|his|her|the)?\s*partners?)\b",
    re.IGNORECASE,
)


def together(text: str) -> bool:
    """Whether a text says its people are together ("two people dance salsa together", "a person
    dances with their partner", "they walk hand in hand"; not "claps their hands together" nor
    "dances without a partner")."""
    return bool(_TOGETHER.search(_NOT_TOGETHER.sub(" ", text)))


def reach(text: str) -> float:
    """The distance a person of ``text`` keeps within of the nearest earlier person; 0: none."""
    return REACH if together(text) else 0.0
