"""The motion sources we know how to read: where their files are, what they are called, whose they are.

A source yields ``RawClip`` records (a file, its texts, its licence); the builder turns each into
22-joint positions. A user's own folder of BVH files is a source too (``folder_source``).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

from . import captions, interhuman

BANDAI_LICENCE = "CC BY-NC 4.0, (c) Bandai Namco Research Inc. (Bandai-Namco-Research-Motiondataset)"
CMU_LICENCE = (
    "CMU Graphics Lab Motion Capture Database terms: free for all uses; the data itself may not be resold. "
    "Obtained from mocap.cs.cmu.edu (NSF EIA-0196217)"
)


@dataclass
class RawClip:
    clip_id: str
    source: str
    path: Path
    texts: list[str]
    licence: str
    skip_frames: int = 0  # leading frames that are not motion (CMU's prepended T-pose)
    frame_time: float | None = None  # seconds a frame, where the file's own header is wrong
    partner: Path | None = None  # the other person's file, for synchronised two-person captures
    partner_texts: list[str] = field(default_factory=list)
    interaction_texts: list[str] = field(default_factory=list)
    split: str | None = None  # the source's own split; None: the builder assigns one


def bandai_source(root: Path) -> list[RawClip]:
    clips = []
    for dataset in sorted(root.glob("dataset-*")):
        contents = (dataset / "cfg" / "content_label.txt").read_text().split()
        styles = (dataset / "cfg" / "style_label.txt").read_text().split()
        for bvh in sorted((dataset / "data").glob("*.bvh.gz")):
            label = json.loads(bvh.with_name(bvh.name.replace(".bvh.gz", ".json")).read_text())
            content = contents[label["content"]].split("_", 1)[1]
            style = styles[label["style"]].split("_", 1)[1]
            clip_id = bvh.name.replace(".bvh.gz", "")
            clips.append(
                RawClip(
                    clip_id, "bandai-namco", bvh, captions.bandai_captions(content, style), BANDAI_LICENCE
                )
            )
    return clips


def cmu_source(root: Path) -> list[RawClip]:
    table = captions.load_cmu_descriptions(root / "cmu-descriptions.csv")
    clips = []
    for bvh in sorted((root / "subjects").glob("*/*.bvh.gz")):
        m = re.match(r"(\d+)_(\d+)", bvh.name)
        subject, trial = int(m.group(1)), int(m.group(2))
        texts = captions.cmu_captions(subject, trial, table)
        if texts:
            clips.append(
                RawClip(f"cmu_{subject:03d}_{trial:02d}", "cmu", bvh, texts, CMU_LICENCE, skip_frames=1)
            )
    return clips


def salsa_source(root: Path) -> list[RawClip]:
    clips = []
    for lead in sorted((root / "60").glob("60_*.bvh.gz")):
        follow = root / "61" / lead.name.replace("60_", "61_", 1)
        if not follow.exists():
            continue
        trial = lead.name.split("_")[1]
        clips.append(
            RawClip(
                f"salsa_{trial}",
                "cmu-salsa",
                lead,
                captions.salsa_person_captions("lead"),
                CMU_LICENCE,
                partner=follow,
                partner_texts=captions.salsa_person_captions("follow"),
                interaction_texts=captions.salsa_interaction_captions(),
            )
        )
    return clips


def interhuman_source(root: Path, licence: str = "as given by the user") -> list[RawClip]:
    """The synchronised pairs of an InterHuman root (either layout), each in the split its lists
    put it in. Each person's texts are its own descriptions where the root has them (FreeMotion's
    ``separate_annots``), else the interaction descriptions, which say what both people do."""
    clips = []
    for split in ("train", "val", "test"):
        try:
            index = interhuman.InterHumanIndex(root, split)
        except FileNotFoundError:
            if split == "train":
                raise
            continue
        for files in index.clips:
            texts, text1, text2 = interhuman.clip_texts(files)
            if not texts:
                continue
            clips.append(
                RawClip(
                    f"interhuman_{files.id}",
                    "interhuman",
                    files.person1,
                    text1 or texts,
                    licence,
                    partner=files.person2,
                    partner_texts=text2 or texts,
                    interaction_texts=texts,
                    split=split,
                )
            )
    return clips


def folder_source(
    root: Path, licence: str = "as given by the user", frame_time: float | None = None
) -> list[RawClip]:
    """Any folder of .bvh / .bvh.gz files; the text is the file name's words (or a .txt beside it).

    A clip's id is its path below ``root`` (``a/walk.bvh`` -> ``user_a__walk``), so files of the
    same name in different folders stay two clips. ``frame_time`` overrides every file's header;
    a ``<name>.json`` beside a file with ``{"frame_time": 0.008333}`` overrides that file's."""
    clips = []
    for bvh in sorted([*root.rglob("*.bvh"), *root.rglob("*.bvh.gz")]):
        stem = bvh.name.removesuffix(".gz").removesuffix(".bvh")
        txt = bvh.with_name(stem + ".txt")
        texts = [t.strip() for t in txt.read_text().splitlines() if t.strip()] if txt.exists() else []
        texts = texts or [re.sub(r"[_\-]+", " ", stem).strip()]
        folder = bvh.parent.relative_to(root).parts
        clip_id = "user_" + "__".join([*folder, stem])
        clips.append(
            RawClip(clip_id, "user", bvh, texts, licence, frame_time=_frame_time(bvh, stem, frame_time))
        )
    return clips


def _frame_time(bvh: Path, stem: str, default: float | None) -> float | None:
    sidecar = bvh.with_name(stem + ".json")
    if not sidecar.exists():
        return default
    try:
        value = json.loads(sidecar.read_text()).get("frame_time", default)
    except (json.JSONDecodeError, AttributeError) as exc:
        raise ValueError(f"{sidecar}: not a JSON object with a frame_time ({exc})") from exc
    if value is not None and not (isinstance(value, int | float) and 0 < value < 1):
        raise ValueError(f"{sidecar}: frame_time must be seconds per frame (0..1), not {value!r}")
    return value


def shared_sources(data_root: Path) -> list[RawClip]:
    """Everything in ../shared/data, in a fixed order."""
    return (
        bandai_source(data_root / "bandai-namco")
        + cmu_source(data_root / "cmu")
        + salsa_source(data_root / "cmu-salsa")
    )
