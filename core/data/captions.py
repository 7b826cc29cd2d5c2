"""The texts the model learns from: captions built from dataset labels.

The text encoder only generalises if it sees varied language for the same motion, so every
labelled clip gets many phrasings (deterministic, in a fixed order: the builder may take the first
one as the clip's representative caption). Sources:

* Bandai-Namco: content x style labels -> subject + verb phrase + style words.
* CMU: the database's terse one-line descriptions -> sentences, plus the raw description.
* CMU salsa (subjects 60 = lead, 61 = follow): fixed per-person and interaction texts.
* Synthetic pairs (two real single-person clips placed by the builder): an arrangement clause
  combined with the two individual captions.

Facts checked on the data (by forward kinematics of the BVH files, not assumed from the labels):
``_L`` joints are the performer's anatomical left, and in ``wave-left-hand`` / ``raise-up-left-hand``
only the left hand moves, so "left hand" means the performer's own left hand. ``bye`` moves the
right hand only; ``byebye`` moves both hands. Dataset-1 ``walk-left`` / ``walk-right`` are not
side steps: the body mostly faces the direction of travel (about 20-45 degrees turned toward the
stage front), walking toward the performer's left / right as seen from the stage front.

The mirrored text of a mirrored clip is core.text_mirror's.
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from pathlib import Path

# --------------------------------------------------------------------------------------------
# Bandai-Namco
# --------------------------------------------------------------------------------------------

# Verb phrases in the third person singular; "|" marks where a one-word adverb goes.
_LEFT_RIGHT_TEMPLATES = {
    "walk-{side}": (
        "walks| to the {side}",
        "walks| toward the {side}",
        "walks| {side}ward",
        "heads| to the {side}",
    ),
    "walk-turn-{side}": (
        "walks and turns| {side}",
        "turns| {side} while walking",
        "walks and turns| to the {side}",
        "walks, turning| to the {side}",
    ),
    "wave-{side}-hand": (
        "waves| with the {side} hand",
        "waves the {side} hand|",
        "waves| with their {side} hand",
        "raises the {side} hand and waves|",
    ),
    "raise-up-{side}-hand": (
        "raises the {side} hand|",
        "raises the {side} hand up|",
        "lifts the {side} hand up|",
        "puts the {side} hand up|",
        "raises the {side} arm|",
    ),
}

CONTENTS: dict[str, tuple[str, ...]] = {
    "walk": ("walks|", "walks| forward", "walks| straight ahead", "is walking| forward"),
    "run": ("runs|", "runs| forward", "jogs| forward", "is running|"),
    "dash": ("dashes| forward", "sprints| forward", "dashes|", "runs at full speed|"),
    "walk-back": ("walks| backwards", "walks| backward", "steps| backwards", "is walking| backwards"),
    "bow": ("bows|", "takes a bow|", "bends forward| in a bow", "gives a bow|"),
    "bye": (
        "waves goodbye| with the right hand",
        "says bye| with a wave of the right hand",
        "waves bye|",
        "waves goodbye|",
    ),
    "byebye": (
        "waves bye-bye| with both hands",
        "waves goodbye| with both hands",
        "says bye-bye| with both hands",
        "waves bye-bye|",
    ),
    "guide": (
        "shows someone the way|",
        "gestures| to show someone the way",
        "guides someone| with a hand gesture",
        "shows the way| with a gesture",
    ),
    "respond": ("responds| to someone", "answers| someone", "reacts| in response to someone"),
    "call": ("calls out| to someone", "calls| to someone", "calls out|"),
    "punch": ("punches|", "throws a punch|", "punches| forward", "strikes| with a fist"),
    "kick": ("kicks|", "throws a kick|", "does a kick|", "kicks| with one leg"),
    "slash": (
        "slashes|",
        "makes a slashing motion|",
        "slashes| as if with a sword",
        "swings an imaginary sword|",
    ),
    "dance-long": ("dances|", "performs a long dance|", "does a dance routine|", "dances| for a while"),
    "dance-short": ("dances|", "does a short dance|", "performs a short dance|", "does a little dance|"),
    "wave-both-hands": (
        "waves| with both hands",
        "waves both hands|",
        "waves both arms|",
        "raises both hands and waves|",
    ),
    "raise-up-both-hands": (
        "raises both hands|",
        "raises both hands up|",
        "lifts both hands up|",
        "puts both hands up|",
        "raises both arms|",
    ),
}
for _key, _phrases in _LEFT_RIGHT_TEMPLATES.items():
    for _side in ("left", "right"):
        CONTENTS[_key.format(side=_side)] = tuple(p.format(side=_side) for p in _phrases)


@dataclass(frozen=True)
class Style:
    """The words one style label can be said with.

    adjectives: attributive ("a happy person"); adverbs: one word goes after the verb, longer ones
    at the end; manners: trailing phrases; nouns: subjects that carry the style themselves;
    genders: which of "man" / "woman" may be the subject without contradicting the style.
    """

    adjectives: tuple[str, ...] = ()
    adverbs: tuple[str, ...] = ()
    manners: tuple[str, ...] = ()
    nouns: tuple[str, ...] = ()
    genders: tuple[str, ...] = ("man", "woman")


_OLD = Style(
    adjectives=("elderly", "old", "aged"),
    manners=("like an old person", "like an elderly person"),
    nouns=("an old man", "an old woman", "a senior"),
)
_TIRED = Style(
    adjectives=("tired", "exhausted", "weary"),
    adverbs=("tiredly", "wearily", "slowly and tiredly"),
    manners=("as if exhausted", "in a tired way"),
)
_MASCULINE = Style(
    adjectives=("masculine", "manly"),
    manners=("in a masculine way", "in a manly style"),
    genders=("man",),
)

STYLES: dict[str, Style] = {
    "normal": Style(adverbs=("normally",), manners=("in a normal way", "in a neutral style")),
    "happy": Style(
        adjectives=("happy", "cheerful", "joyful"),
        adverbs=("happily", "cheerfully", "joyfully"),
        manners=("in a happy manner", "with joy"),
    ),
    "sad": Style(
        adjectives=("sad", "unhappy", "gloomy"),
        adverbs=("sadly", "gloomily"),
        manners=("in a sad manner", "looking sad"),
    ),
    "angry": Style(
        adjectives=("angry", "furious", "irritated"),
        adverbs=("angrily", "furiously"),
        manners=("in an angry manner", "in anger"),
    ),
    "proud": Style(
        adjectives=("proud", "confident"),
        adverbs=("proudly", "confidently"),
        manners=("in a proud manner", "with pride"),
    ),
    "not-confident": Style(
        adjectives=("timid", "shy", "insecure"),
        adverbs=("timidly", "shyly", "hesitantly"),
        manners=("without confidence", "in an unsure way"),
    ),
    "masculinity": _MASCULINE,
    "masculine": _MASCULINE,
    "feminine": Style(
        adjectives=("feminine", "ladylike"),
        manners=("in a feminine way", "in a feminine style"),
        genders=("woman",),
    ),
    "childish": Style(
        adjectives=("childish", "childlike", "playful"),
        adverbs=("childishly", "playfully"),
        manners=("like a child", "in a childish way"),
        nouns=("a child", "a kid"),
    ),
    "old": _OLD,
    "elderly": _OLD,
    "tired": _TIRED,
    "exhausted": _TIRED,
    "active": Style(
        adjectives=("energetic", "active", "lively"),
        adverbs=("energetically", "vigorously"),
        manners=("full of energy", "in an energetic way"),
    ),
    "musical": Style(
        adjectives=("theatrical", "dramatic"),
        adverbs=("theatrically", "dramatically"),
        manners=("like a musical performer", "in a musical-theatre style"),
        nouns=("a stage performer",),
    ),
    "giant": Style(
        adjectives=("giant", "huge", "hulking"),
        adverbs=("heavily",),
        manners=("like a giant",),
        nouns=("a giant",),
    ),
    # Japanese "chinpira": a small-time thug / street delinquent.
    "chimpira": Style(
        adjectives=("thuggish", "delinquent"),
        adverbs=("with a swagger",),
        manners=("like a thug", "like a street punk", "in a thuggish way"),
        nouns=("a thug", "a delinquent"),
    ),
    "youthful": Style(
        adjectives=("youthful", "young"),
        adverbs=("youthfully",),
        manners=("in a youthful way", "with youthful energy"),
        nouns=("a young man", "a young woman"),
    ),
}

GENERIC_SUBJECTS = ("a person", "someone", "the person", "the character", "somebody")
_GENDERED_SUBJECTS = {"man": ("a man", "the man"), "woman": ("a woman", "the woman")}


def article(word: str) -> str:
    """'a' or 'an' for the word that follows (by spelling: enough for our vocabulary)."""
    return "an" if word[:1].lower() in "aeiou" and not word.lower().startswith(("one", "uni", "use")) else "a"


def _phrase(vp: str, adverb: str = "") -> str:
    """Fill the adverb slot of a verb phrase: one word at '|', longer phrases at the end."""
    head, _, tail = vp.partition("|")
    if not adverb:
        return (head + tail).strip()
    if " " in adverb:
        return f"{head}{tail} {adverb}".strip()
    return f"{head} {adverb}{tail}".strip()


def _dedupe(texts) -> list[str]:
    seen, out = set(), []
    for t in texts:
        t = re.sub(r"\s+", " ", t).strip()
        if t and t not in seen:
            seen.add(t)
            out.append(t)
    return out


def bandai_captions(content: str, style: str) -> list[str]:
    """Many phrasings of one Bandai-Namco clip, deterministic; the first names content and style.

    ``content`` / ``style`` are the label words without the ``dataset-N_`` prefix, e.g. ("walk-back",
    "proud"). Raises KeyError for a label we have no words for.
    """
    vps = CONTENTS[content]
    st = STYLES[style]
    subjects = GENERIC_SUBJECTS + tuple(s for g in st.genders for s in _GENDERED_SUBJECTS[g])
    nouns = ("person",) + (st.genders if len(st.genders) > 1 else ())  # not "a masculine man"
    out: list[str] = []
    if style == "normal":  # plain first: for the normal style the unstyled text is the caption
        out += [f"{s} {_phrase(vp)}" for vp in vps for s in subjects]
    turn = 0

    def subject() -> str:
        nonlocal turn
        turn += 1
        return subjects[(turn - 1) % len(subjects)]

    for i, adj in enumerate(st.adjectives):  # "a happy person bows"
        for j, vp in enumerate(vps):
            out.append(f"{article(adj)} {adj} {nouns[(i + j) % len(nouns)]} {_phrase(vp)}")
    for noun in st.nouns:  # "a child bows"
        for vp in vps:
            out.append(f"{noun} {_phrase(vp)}")
    for adv in st.adverbs:  # "someone walks slowly and tiredly", "a man happily bows"
        for vp in vps:
            out.append(f"{subject()} {_phrase(vp, adv)}")
        if " " not in adv:
            out.append(f"{subject()} {adv} {_phrase(vps[0])}")
    for manner in st.manners:  # "a person walks backwards in a proud manner"
        for vp in vps:
            out.append(f"{subject()} {_phrase(vp)} {manner}")
    if style != "normal":  # the unstyled marginal: "a person bows"
        out += [f"{s} {_phrase(vp)}" for vp in vps[:2] for s in subjects[:2]]
    return _dedupe(_agree(t) for t in out)


def _agree(caption: str) -> str:
    """'the man waves with their left hand' -> '... his left hand' (likewise 'her' for a woman)."""
    words = caption.split(" ", 3)
    if "man" in words[:3]:
        return caption.replace(" their ", " his ")
    if "woman" in words[:3]:
        return caption.replace(" their ", " her ")
    return caption


# --------------------------------------------------------------------------------------------
# CMU
# --------------------------------------------------------------------------------------------


def load_cmu_descriptions(path: str | Path) -> dict[tuple[int, int], str]:
    """(subject, trial) -> CMU's own description, as written (stripped); empty ones are kept as ''."""
    table = {}
    with open(path, newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            try:
                key = (int(row["Subject"]), int(row["Trial #"]))
            except (TypeError, ValueError):
                continue
            table[key] = (row.get("Motion Description") or "").strip()
    return table


def _words(text: str) -> frozenset[str]:
    return frozenset(text.split())


# Base verbs whose third person we may form; anything else is read as a noun phrase ("does X").
_VERBS = _words(
    """walk run jog jump hop skip climb hang swing sit stand turn dangle rock lower lift bend scoop rise
    punch strike kick wash dance dribble shoot throw catch push pull step march crawl roll spin wave bow
    stretch squat lean reach pick put carry sweep mop wipe clean drink eat look balance fall get go stop
    start slide stumble limp sneak swim box fight hit grab open close wait sway shake clap point salute
    kneel crouch lie drag hammer play leap twist tiptoe shuffle stomp stagger sidestep skate pace pivot
    flip cartwheel hug greet argue lay hold drop use screw unscrew cast fish read write sing type
    link"""
)
VERBS = _VERBS  # read by core.library to caption a studio's take names
_VERB_NOUNS = _words("walk run jog dribble jump hop turn kick punch step spin leap skip")
_ADVERB_OF = {
    "slow": "slowly",
    "brisk": "briskly",
    "quick": "quickly",
    "fast": "fast",
    "casual": "casually",
    "forward": "forward",
    "backward": "backward",
    "backwards": "backwards",
    "sideways": "sideways",
    "careful": "carefully",
}
_MASS_NOUNS = _words("swordplay ballet yoga karate boxing gymnastics salsa")
_NOT_PLURAL = _words("sideways backwards forwards towards across its this always")
_STOP_WORDS = _words("in on at to of above below under over with a an the en de from into")
_PHRASE_FIXES = {  # terse CMU idioms that no rule reads well
    "legs push off against": "push off with the legs",
    "to ground": "to the ground",
}
_BODY_PARTS = _words("arm leg hand foot head")
_BODY_PARTS_PLURAL = _words("arms legs hands feet")
# context before " - ": where it happened, or the activity it belongs to
_LOCATIONS = {"playground": "on a playground", "stairs": "on the stairs", "kitchen": "in a kitchen"}
_ACTIVITIES_VP = {  # "a person plays basketball, dribbles forward and shoots"
    "basketball": "plays basketball",
    "football": "plays football",
    "soccer": "plays soccer",
    "golf": "plays golf",
    "baseball": "plays baseball",
    "tennis": "plays tennis",
    "boxing": "boxes",
}
_ACTIVITIES_WITH = {"dance": "dances", "ballet": "dances ballet"}  # "a person dances with a pirouette"


def _third_person(verb: str) -> str:
    irregular = {"be": "is", "have": "has", "do": "does", "go": "goes"}
    if verb in irregular:
        return irregular[verb]
    if verb.endswith(("s", "sh", "ch", "x", "z", "o")):
        return verb + "es"
    if len(verb) > 1 and verb.endswith("y") and verb[-2] not in "aeiou":
        return verb[:-1] + "ies"
    return verb + "s"


def _base_of_gerund(word: str) -> str | None:
    if not word.endswith("ing") or len(word) < 5:
        return None
    stem = word[:-3]
    for cand in (stem, stem + "e", stem[:-1] if len(stem) > 2 and stem[-1] == stem[-2] else None):
        if cand and cand in _VERBS:
            return cand
    return None


def _noun_phrase(np_: str) -> str:
    """Add an indefinite article where a singular countable noun phrase needs one."""
    words = np_.split()
    head = []
    for w in words:
        if w in _STOP_WORDS:
            break
        head.append(w)
    plural = any(
        w.endswith("s") and not w.endswith(("ss", "us", "is")) and w not in _NOT_PLURAL for w in head
    )
    if plural or np_ in _MASS_NOUNS or words[0].endswith("ing") or words[-1].endswith("ing"):
        return np_
    return f"{article(np_)} {np_}"


def _verb_phrase(action: str) -> str:
    """One terse CMU action -> a third-person verb phrase ("slow walk" -> "walks slowly")."""
    if "/" in action:
        alts = [a.strip() for a in action.split("/") if a.strip()]
        if all(a.split()[0] in _VERBS for a in alts):
            return " or ".join(_verb_phrase(a) for a in alts)
        action = " or ".join(alts)
    words = action.split()
    first = words[0]
    base = first if first in _VERBS else _base_of_gerund(first)
    if base:
        rest = words[1:]
        if rest and rest[0] == "self":
            rest[0] = "themselves"
        if rest and rest[0] in _BODY_PARTS:
            rest.insert(0, article(rest[0]))
        elif rest and rest[0] in _BODY_PARTS_PLURAL:
            rest.insert(0, "their")
        return " ".join([_third_person(base), *rest])
    if len(words) > 1 and words[-1] in _VERB_NOUNS and all(w in _ADVERB_OF for w in words[:-1]):
        return " ".join([_third_person(words[-1]), *(_ADVERB_OF[w] for w in words[:-1])])
    return "does " + _noun_phrase(action)


def _as_noun_phrase(action: str) -> str:
    if "/" in action:
        action = " or ".join(a.strip() for a in action.split("/") if a.strip())
    return _noun_phrase(action)


def _join(items: list[str]) -> str:
    if len(items) <= 1:
        return "".join(items)
    return ", ".join(items[:-1]) + " and " + items[-1]


def clean_cmu_description(desc: str) -> str:
    """Lower-case words of a CMU description: CamelCase and underscores split, take numbers and
    processing tags ("CleanedGRS") and the two-subject note dropped."""
    s = re.sub(r"\((?:2 subjects[^)]*|human subject)\)", " ", desc)
    s = re.sub(r"\bcleaned\s*grs\b", " ", s, flags=re.IGNORECASE)
    s = re.sub(r"(?<=[a-z])(?=[A-Z])|(?<=[A-Z])(?=[A-Z][a-z])", " ", s)
    s = s.replace("_", " ")
    s = re.sub(r"(?<=[a-zA-Z])\d+\b", "", s)
    s = s.lower()
    s = re.sub(r"\s*([,;])\s*", r"\1 ", s)
    return re.sub(r"\s+", " ", s).strip(" ,;")


def cmu_sentence(desc: str, subject: str = "a person") -> str:
    """A sentence from a CMU description: 'playground - forward jumps, turn around' ->
    'a person does forward jumps on a playground and turns around'."""
    s = clean_cmu_description(desc)
    if not s:
        return ""
    for old, new in _PHRASE_FIXES.items():
        s = re.sub(rf"\b{re.escape(old)}\b", new, s)
    context, sep, rest = s.partition(" - ")
    if not sep:
        context, rest = "", s
    rest = rest.replace(" - ", ", ")
    rest = re.sub(rf" and (?=(?:{'|'.join(sorted(_VERBS))})\b)", ", ", rest)  # "walk and turn"
    actions = [re.sub(r"^and ", "", a.strip()) for a in re.split(r"[,;]", rest)]
    actions = [a for a in actions if a]
    if not actions:
        return ""
    if context in _ACTIVITIES_WITH:
        return f"{subject} {_ACTIVITIES_WITH[context]} with {_join([_as_noun_phrase(a) for a in actions])}"
    vps = [_verb_phrase(a) for a in actions]
    if context in _LOCATIONS:
        vps[0] = f"{vps[0]} {_LOCATIONS[context]}"
    elif context in _ACTIVITIES_VP:
        vps.insert(0, _ACTIVITIES_VP[context])
    elif context:
        return f"{context}: {subject} {_join(vps)}"
    return f"{subject} {_join(vps)}"


def cmu_captions(subject: int, trial: int, table: dict[tuple[int, int], str]) -> list[str]:
    """Sentences for one CMU trial plus its lower-cased description; [] if CMU gives no description.

    Raises KeyError for a (subject, trial) the table does not have.
    """
    desc = table[(subject, trial)]
    if not desc.strip():
        return []
    return _dedupe(
        [
            cmu_sentence(desc, "a person"),
            cmu_sentence(desc, "someone"),
            clean_cmu_description(desc),
            re.sub(r"\s+", " ", desc.strip().lower()),
        ]
    )


# --------------------------------------------------------------------------------------------
# Two people: CMU salsa pairs and synthetic pairs
# --------------------------------------------------------------------------------------------

# Line-aligned like InterHuman's annots / separate_annots: index i of the three lists go together.
SALSA_LEAD = (
    "the lead dancer leads a salsa dance with a partner",
    "a person dances salsa, leading their partner",
    "someone leads their partner in a salsa dance",
    "a person dances salsa as the leader",
    "a salsa dancer leads a partner through the steps",
    "a person dances salsa with a partner, taking the lead",
)
SALSA_FOLLOW = (
    "the follower dances salsa with a partner, following the lead",
    "a person dances salsa, following their partner's lead",
    "someone follows their partner's lead in a salsa dance",
    "a person dances salsa as the follower",
    "a salsa dancer follows a partner through the steps",
    "a person dances salsa with a partner who leads",
)
SALSA_PAIR = (
    "two people dance salsa together",
    "a couple dances salsa, one leading and one following",
    "one person leads and the other follows in a salsa dance",
    "two dancers perform a salsa together",
    "two people dance salsa as partners",
    "a pair of dancers dance salsa with each other",
)


def salsa_person_captions(role: str) -> list[str]:
    """Per-person texts of a salsa partner; role is 'lead' (CMU subject 60) or 'follow' (61)."""
    if role not in ("lead", "follow"):
        raise ValueError(f"salsa role must be 'lead' or 'follow', not {role!r}")
    return list(SALSA_LEAD if role == "lead" else SALSA_FOLLOW)


def salsa_interaction_captions() -> list[str]:
    return list(SALSA_PAIR)


# clause (with its own verb), and an adverbial for when both people do the same thing
ARRANGEMENTS: dict[str, tuple[tuple[str, ...], str]] = {
    "facing": (("two people face each other", "two people stand facing each other"), "facing each other"),
    "side_by_side": (("two people are side by side", "two people are next to each other"), "side by side"),
    "approaching": (
        ("two people approach each other", "two people come toward each other"),
        "toward each other",
    ),
    "behind": (
        ("one person is behind the other", "two people, one behind the other"),
        "one behind the other",
    ),
    "apart": (("two people are some distance apart", "two people are apart from each other"), "apart"),
}

# A walker placed so that its walk ends in front of the other person (core.data.sampling).
WALK_OVER_TEXTS = (
    "a person walks over to them",
    "someone walks up to the other person",
    "a person walks toward the other person",
    "a person approaches them",
)


def walk_over_captions(caption_a: str) -> list[str]:
    """Interaction texts of a walk-over pair: person b walks up to person a, who does ``caption_a``."""
    a = strip_subject(caption_a)
    if a is None:
        return ["one person walks over to the other", "one person walks up to the other"]
    return _dedupe(
        [
            f"one person walks over to the other, who {a}",
            f"someone walks up to a person who {a}",
            f"one person {a} as the other walks over to them",
        ]
    )


_SUBJECT_RE = re.compile(
    r"^(?:someone|somebody|"
    r"(?:(?:a|an|the)\s+)(?:[\w-]+\s+){0,2}?"
    r"(?:person|man|woman|character|child|kid|giant|thug|delinquent|senior|performer|dancer|"
    r"lead dancer|follower|leader|figure|people))\s+",
    re.IGNORECASE,
)


def strip_subject(caption: str) -> str | None:
    """'a happy person bows' -> 'bows'; None if the caption does not start with a subject we know."""
    c = caption.strip()
    m = _SUBJECT_RE.match(c)
    if not m or not c[m.end() :].strip():
        return None
    return c[m.end() :].strip()


def plural_verb_phrase(vp: str) -> str:
    """'walks slowly' -> 'walk slowly' (the first word from third person singular to plural)."""
    first, _, rest = vp.partition(" ")
    irregular = {"is": "are", "has": "have", "does": "do", "goes": "go"}
    if first in irregular:
        base = irregular[first]
    elif first.endswith("ies") and len(first) > 4:
        base = first[:-3] + "y"
    elif first.endswith(("sses", "shes", "ches", "xes", "zes", "oes")):
        base = first[:-2]
    elif first.endswith("s") and not first.endswith("ss"):
        base = first[:-1]
    else:
        base = first
    return f"{base} {rest}".strip()


def synthetic_interaction_captions(caption_a: str, caption_b: str, arrangement: str) -> list[str]:
    """Interaction texts for two single-person clips the builder placed relative to each other.

    ``arrangement`` is one of ARRANGEMENTS ("facing", "side_by_side", "approaching", "behind",
    "apart"). E.g. ("a person waves", "someone bows", "facing") -> "two people face each other; one
    waves while the other bows", ...; the same action twice -> "two people walk side by side", ...
    """
    clauses, adverbial = ARRANGEMENTS[arrangement]
    a, b = strip_subject(caption_a), strip_subject(caption_b)
    if a is None or b is None:  # not a caption of ours: quote both
        return _dedupe(
            f"{c}. the first: {caption_a.strip()}. the second: {caption_b.strip()}" for c in clauses
        )
    if a == b:
        both = plural_verb_phrase(a)
        return _dedupe(
            [
                f"two people {both} {adverbial}",
                f"the two of them {both} {adverbial}",
                f"{clauses[1]}; both {both}",
            ]
        )
    return _dedupe(
        [
            f"{clauses[0]}; one {a} while the other {b}",
            f"{clauses[1]}: one {a}, the other {b}",
            f"{clauses[0]}; one person {a} and the other {b}",
        ]
    )
