"""The table of known rigs and skeletons (``rigs.json``), read once for both of its users.

Data import (:mod:`core.joint_maps`) needs, per canonical joint, where the joint *is* (a source
joint, a blend of joints, an End Site); retargeting (the add-on's ``bone_maps``) needs which bone
*rotates* there. For most rigs the two are the same names, so the table gives each rig's names
once and records only where they differ. Per rig:

- ``sides``: the left and right tokens that replace ``{s}`` in the limb patterns;
- ``trunk``: pelvis, spine1-3, neck, head; ``limbs``: hip, knee, ankle, foot, collar, shoulder,
  elbow, wrist (one pattern for both sides). A spec is a joint name, a ``{name: weight}`` blend
  (weights sum to 1), or a list of alternatives; ``"<joint>/end"`` is an End Site;
- ``bones``: the retargeting bone where it is not the spec itself (a blend has none), keyed by
  canonical joint or limb stem; ``null`` leaves the joint unmapped (composed through), a list gives
  alternatives (the first the rig has);
- ``unit_scale`` (metres per unit, null: measure), ``up_axis``, ``require`` (extra names that tell
  a skeleton from a look-alike), ``properties`` (control-rig switches the retargeter keys),
  ``data: false`` for control rigs that are no data source, ``label`` for the panel, ``notes``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from .skeleton import JOINT_NAMES

TABLE_PATH = Path(__file__).with_name("rigs.json")
END_SITE_SUFFIX = "/end"
TRUNK = ("pelvis", "spine1", "spine2", "spine3", "neck", "head")
LIMBS = ("hip", "knee", "ankle", "foot", "collar", "shoulder", "elbow", "wrist")


@dataclass(frozen=True)
class Rig:
    """One row of the table, sides expanded: ``joints`` canonical -> data spec (None when the rig
    is no data source), ``bones`` canonical -> bone name alternatives (joints left out are
    unmapped), ``properties`` (bone, property, value)."""

    name: str
    label: str
    description: str
    unit_scale: float | None
    up_axis: str
    required: tuple[str, ...]
    joints: dict[str, object] | None
    bones: dict[str, tuple[str, ...]]
    properties: tuple[tuple[str, str, float], ...]


def _sided(spec, token: str):
    if spec is None or isinstance(spec, str):
        return None if spec is None else spec.replace("{s}", token)
    if isinstance(spec, list):
        return [_sided(o, token) for o in spec]
    return {k.replace("{s}", token): w for k, w in spec.items()}


def _bone_options(spec) -> tuple[str, ...]:
    """The bone alternatives a spec names by itself: plain joint names, no End Sites, no blends."""
    options = spec if isinstance(spec, list) else [spec]
    return tuple(o for o in options if isinstance(o, str) and not o.endswith(END_SITE_SUFFIX))


def _rig(name: str, row: dict) -> Rig:
    left, right = row["sides"]
    specs: dict[str, object] = dict(row["trunk"])
    overrides: dict[str, object] = {}
    for key, value in row.get("bones", {}).items():
        if key in LIMBS:
            overrides[f"left_{key}"] = _sided(value, left)
            overrides[f"right_{key}"] = _sided(value, right)
        else:
            overrides[key] = value
    for stem in LIMBS:
        specs[f"left_{stem}"] = _sided(row["limbs"][stem], left)
        specs[f"right_{stem}"] = _sided(row["limbs"][stem], right)
    unknown = sorted(set(specs) - set(JOINT_NAMES)) + sorted(set(overrides) - set(JOINT_NAMES))
    if unknown or len(specs) != len(JOINT_NAMES):
        raise ValueError(f"{TABLE_PATH.name}: rig {name!r} names {unknown or 'too few joints'}")
    bones: dict[str, tuple[str, ...]] = {}
    for joint in JOINT_NAMES:
        chosen = overrides.get(joint, specs[joint])
        if joint in overrides and overrides[joint] is None:
            continue
        options = _bone_options(chosen)
        if not options and joint not in overrides and specs[joint] is not None:
            raise ValueError(
                f"{TABLE_PATH.name}: rig {name!r} needs a bone for {joint!r} (its spec is a blend)"
            )
        if options:
            bones[joint] = options
    is_data = row.get("data", True)
    if is_data and any(s is None for s in specs.values()):
        raise ValueError(f"{TABLE_PATH.name}: data rig {name!r} leaves a joint without a source")
    properties = []
    for bone, prop, value in row.get("properties", ()):
        for token in dict.fromkeys((left, right) if "{s}" in bone else ("",)):
            properties.append((bone.replace("{s}", token), prop, float(value)))
    return Rig(
        name=name,
        label=row["label"],
        description=row["description"],
        unit_scale=row.get("unit_scale"),
        up_axis=row.get("up_axis", "Y"),
        required=tuple(row.get("require", ())),
        joints=specs if is_data else None,
        bones=bones,
        properties=tuple(properties),
    )


def load_table(path: str | Path = TABLE_PATH) -> dict[str, Rig]:
    """Every rig of the table, in its order (which is detection priority)."""
    data = json.loads(Path(path).read_text(encoding="utf-8"))
    return {name: _rig(name, row) for name, row in data["rigs"].items()}


RIGS: dict[str, Rig] = load_table()
