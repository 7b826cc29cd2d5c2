"""Motion and rig fixtures for the retarget/keyframe tests: a synthetic walk built through core's
forward kinematics (so rotations, positions and offsets agree as the contract says), and a small
BVH file in Bandai-Namco joint naming with an A-pose rest and one with the CMU skeleton, for Blender's own
BVH importer."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from core.motion import forward_kinematics
from core.rotations import axis_angle_to_matrix
from core.scene import PersonMotion
from core.skeleton import JOINT_INDEX, MIRROR_INDEX, NUM_JOINTS, REST_OFFSETS

J = JOINT_INDEX


def _rot(axis, angle) -> np.ndarray:
    axis = np.asarray(axis, dtype=np.float64)
    angle = np.asarray(angle, dtype=np.float64)
    return axis_angle_to_matrix(angle[..., None] * axis / np.linalg.norm(axis))


def walk(frames: int = 90, speed: float = 1.1, turn: float = 0.4, seed: int = 0) -> PersonMotion:
    """A walking person (30 fps): gait rotations on legs, spine and arms, a turning heading, some
    random twist on every joint, feet put on the floor. Contacts mark each stance phase; the root
    moves at ``speed`` regardless of the legs, so the stance foot slides unless it is planted."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / 30.0
    phase = 2 * np.pi * 0.9 * t
    # Bone lengths off the canonical ones by a few percent, the same on both sides.
    stretch = 1.0 + 0.05 * rng.standard_normal(NUM_JOINTS).clip(-1, 1)
    stretch = np.maximum(stretch, stretch[list(MIRROR_INDEX)])
    offsets = REST_OFFSETS * stretch[:, None]
    R = np.tile(np.eye(3), (frames, NUM_JOINTS, 1, 1))
    heading = turn * t
    R[:, 0] = (
        _rot([0, 1, 0], heading)
        @ _rot([1, 0, 0], 0.05 * np.sin(2 * phase))
        @ _rot([0, 0, 1], 0.04 * np.sin(phase))
    )
    for side, sign in (("left", 1.0), ("right", -1.0)):
        p = phase if side == "left" else phase + np.pi
        R[:, J[f"{side}_hip"]] = _rot([1, 0, 0], -0.45 * np.sin(p)) @ _rot([0, 0, 1], sign * 0.05)
        R[:, J[f"{side}_knee"]] = _rot([1, 0, 0], 0.6 * np.maximum(0, np.cos(p)) + 0.05)
        R[:, J[f"{side}_ankle"]] = _rot([1, 0, 0], -0.15 * np.sin(p))
        R[:, J[f"{side}_collar"]] = _rot([0, 0, 1], -sign * 0.1)
        R[:, J[f"{side}_shoulder"]] = _rot([1, 0, 0], 0.4 * np.sin(p + np.pi)) @ _rot([0, 0, 1], -sign * 1.2)
        R[:, J[f"{side}_elbow"]] = _rot([0, 1, 0], sign * (0.3 + 0.2 * np.sin(p)))
        R[:, J[f"{side}_wrist"]] = _rot([0, 0, 1], -sign * 0.2 * np.sin(p))
    for j in ("spine1", "spine2", "spine3"):
        R[:, J[j]] = _rot([0, 1, 0], 0.08 * np.sin(phase)) @ _rot([1, 0, 0], 0.03)
    R[:, J["neck"]] = _rot([1, 0, 0], 0.1)
    R[:, J["head"]] = _rot([0, 1, 0], 0.2 * np.sin(0.5 * phase))
    # Random-but-plausible extra twist and wobble on every joint below the pelvis.
    wobble = 0.08 * rng.standard_normal((NUM_JOINTS, 3))
    R[:, 1:] = R[:, 1:] @ _rot(
        wobble[1:] / np.linalg.norm(wobble[1:], axis=-1, keepdims=True), np.linalg.norm(wobble[1:], axis=-1)
    )
    forward = np.stack([np.sin(heading), np.zeros(frames), np.cos(heading)], -1)
    root = np.cumsum(forward * speed / 30.0, axis=0) + np.array([0.3, 0.0, -0.5])
    positions = forward_kinematics(R, root, offsets)
    lift = positions[..., 1].min(axis=1)
    root[:, 1] -= lift
    positions[..., 1] -= lift[:, None]
    # Stance: the leg whose ankle is lower (ties: both), held where it is nearly still.
    ankles = positions[:, [J["left_ankle"], J["right_ankle"]], 1]
    lower = ankles - ankles.min(axis=1, keepdims=True) < 0.03
    contacts = np.zeros((frames, 4), dtype=np.float32)
    contacts[:, 0] = contacts[:, 1] = lower[:, 0]
    contacts[:, 2] = contacts[:, 3] = lower[:, 1]
    return PersonMotion("a person walks", positions, R, root, contacts, offsets)


# A Bandai-Namco-named skeleton (cm, Y up) in an A-pose with the bones a little off the canonical
# T-pose, as a real capture's rest would be: (name, parent, offset).
BANDAI_JOINTS = (
    ("joint_Root", None, (0.0, 0.0, 0.0)),
    ("Hips", "joint_Root", (0.0, 95.0, 0.0)),
    ("Spine", "Hips", (0.0, 9.0, -1.0)),
    ("Chest", "Spine", (0.0, 18.0, 1.5)),
    ("Neck", "Chest", (0.0, 17.0, 0.0)),
    ("Head", "Neck", (0.0, 9.0, 1.0)),
    ("Shoulder_L", "Chest", (3.0, 14.0, 0.0)),
    ("UpperArm_L", "Shoulder_L", (13.0, -1.0, 0.0)),
    ("LowerArm_L", "UpperArm_L", (19.8, -19.8, 0.0)),
    ("Hand_L", "LowerArm_L", (17.7, -17.7, 1.0)),
    ("Shoulder_R", "Chest", (-3.0, 14.0, 0.0)),
    ("UpperArm_R", "Shoulder_R", (-13.0, -1.0, 0.0)),
    ("LowerArm_R", "UpperArm_R", (-19.8, -19.8, 0.0)),
    ("Hand_R", "LowerArm_R", (-17.7, -17.7, 1.0)),
    ("UpperLeg_L", "Hips", (9.5, -5.0, 0.0)),
    ("LowerLeg_L", "UpperLeg_L", (0.0, -42.0, 0.5)),
    ("Foot_L", "LowerLeg_L", (0.0, -41.0, -1.0)),
    ("Toes_L", "Foot_L", (0.0, -6.0, 13.0)),
    ("UpperLeg_R", "Hips", (-9.5, -5.0, 0.0)),
    ("LowerLeg_R", "UpperLeg_R", (0.0, -42.0, 0.5)),
    ("Foot_R", "LowerLeg_R", (0.0, -41.0, -1.0)),
    ("Toes_R", "Foot_R", (0.0, -6.0, 13.0)),
)
END_SITES = {
    "Head": (0.0, 15.0, 0.0),
    "Hand_L": (8.0, -8.0, 0.0),
    "Hand_R": (-8.0, -8.0, 0.0),
    "Toes_L": (0.0, 0.0, 6.0),
    "Toes_R": (0.0, 0.0, 6.0),
}


def write_bandai_bvh(path: Path, frames: int = 2) -> Path:
    """A BVH file with the Bandai-Namco hierarchy, 6 channels per joint (as the real data), rest pose
    repeated for ``frames`` frames."""
    children: dict[str | None, list[int]] = {}
    for i, (_, parent, _) in enumerate(BANDAI_JOINTS):
        children.setdefault(parent, []).append(i)
    lines: list[str] = ["HIERARCHY"]
    channel_values: list[float] = []

    def emit(i: int, depth: int) -> None:
        name, parent, offset = BANDAI_JOINTS[i]
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if parent is None else 'JOINT'} {name}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {offset[0]:.4f} {offset[1]:.4f} {offset[2]:.4f}")
        lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
        channel_values.extend([*offset, 0.0, 0.0, 0.0])
        for c in children.get(name, []):
            emit(c, depth + 1)
        if name in END_SITES:
            e = END_SITES[name]
            lines.append(f"{pad}  End Site")
            lines.append(f"{pad}  {{")
            lines.append(f"{pad}    OFFSET {e[0]:.4f} {e[1]:.4f} {e[2]:.4f}")
            lines.append(f"{pad}  }}")
        lines.append(f"{pad}}}")

    emit(children[None][0], 0)
    lines += ["MOTION", f"Frames: {frames}", "Frame Time: 0.0333333"]
    row = " ".join(f"{v:.4f}" for v in channel_values)
    lines += [row] * frames
    path.write_text("\n".join(lines) + "\n")
    return path


# The CMU skeleton (subject 01's ASF) as the common CMU BVH conversions lay it out, in their units
# (about 5.6 cm): LHipJoint, LowerBack, Neck and both Shoulders are zero-length joints, sitting on
# their parent's joint, so Blender's importer makes bones whose head is their parent's head.
CMU_JOINTS = (
    ("Hips", None, (0.0, 0.0, 0.0)),
    ("LHipJoint", "Hips", (0.0, 0.0, 0.0)),
    ("LeftUpLeg", "LHipJoint", (1.65674, -1.80282, 0.62477)),
    ("LeftLeg", "LeftUpLeg", (2.59720, -7.13576, 0.0)),
    ("LeftFoot", "LeftLeg", (2.49236, -6.84770, 0.0)),
    ("LeftToeBase", "LeftFoot", (0.19704, -0.54136, 2.14581)),
    ("RHipJoint", "Hips", (0.0, 0.0, 0.0)),
    ("RightUpLeg", "RHipJoint", (-1.61070, -1.80282, 0.62476)),
    ("RightLeg", "RightUpLeg", (-2.59502, -7.12977, 0.0)),
    ("RightFoot", "RightLeg", (-2.46780, -6.78024, 0.0)),
    ("RightToeBase", "RightFoot", (-0.23024, -0.63258, 2.13368)),
    ("LowerBack", "Hips", (0.0, 0.0, 0.0)),
    ("Spine", "LowerBack", (0.01961, 2.05450, -0.14112)),
    ("Spine1", "Spine", (0.01021, 2.06436, -0.05921)),
    ("Neck", "Spine1", (0.0, 0.0, 0.0)),
    ("Neck1", "Neck", (0.00713, 1.56711, 0.14968)),
    ("Head", "Neck1", (0.03429, 1.56041, -0.10006)),
    ("LeftShoulder", "Spine1", (0.0, 0.0, 0.0)),
    ("LeftArm", "LeftShoulder", (3.54205, 0.90436, -0.17364)),
    ("LeftForeArm", "LeftArm", (4.86513, 0.0, 0.0)),
    ("LeftHand", "LeftForeArm", (3.35554, 0.0, 0.0)),
    ("RightShoulder", "Spine1", (0.0, 0.0, 0.0)),
    ("RightArm", "RightShoulder", (-3.49802, 0.75994, -0.32616)),
    ("RightForeArm", "RightArm", (-5.02649, 0.0, 0.0)),
    ("RightHand", "RightForeArm", (-3.36431, 0.0, 0.0)),
)
CMU_END_SITES = {
    "LeftToeBase": (0.0, 0.0, 1.11249),
    "RightToeBase": (0.0, 0.0, 1.11569),
    "Head": (0.01305, 1.62560, -0.04744),
    "LeftHand": (0.7, 0.0, 0.0),
    "RightHand": (-0.7, 0.0, 0.0),
}
# The same bones under their ASF names (CMU's own skeleton files), for the "cmu-asf" rig.
CMU_ASF_NAMES = {
    "Hips": "root",
    "LowerBack": "lowerback",
    "Spine": "upperback",
    "Spine1": "thorax",
    "Neck": "lowerneck",
    "Neck1": "upperneck",
    "Head": "head",
    **{
        f"{side}{bvh}": f"{side[0].lower()}{asf}"
        for side in ("Left", "Right")
        for bvh, asf in (
            ("UpLeg", "femur"),
            ("Leg", "tibia"),
            ("Foot", "foot"),
            ("ToeBase", "toes"),
            ("Shoulder", "clavicle"),
            ("Arm", "humerus"),
            ("ForeArm", "radius"),
            ("Hand", "wrist"),
        )
    },
    "LHipJoint": "lhipjoint",
    "RHipJoint": "rhipjoint",
}


def write_cmu_bvh(path: Path, asf_names: bool = False, frames: int = 2) -> Path:
    """A BVH file with the CMU skeleton (zero-length joints included), rest pose repeated, in the
    common conversions' naming or, with ``asf_names``, CMU's ASF bone names."""
    rename = CMU_ASF_NAMES if asf_names else {}
    children: dict[str | None, list[int]] = {}
    for i, (_, parent, _) in enumerate(CMU_JOINTS):
        children.setdefault(parent, []).append(i)
    lines: list[str] = ["HIERARCHY"]
    channels = 0

    def emit(i: int, depth: int) -> None:
        nonlocal channels
        name, parent, offset = CMU_JOINTS[i]
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if parent is None else 'JOINT'} {rename.get(name, name)}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {offset[0]:.5f} {offset[1]:.5f} {offset[2]:.5f}")
        if parent is None:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation")
            channels += 6
        else:
            lines.append(f"{pad}  CHANNELS 3 Zrotation Yrotation Xrotation")
            channels += 3
        for c in children.get(name, []):
            emit(c, depth + 1)
        if name in CMU_END_SITES:
            e = CMU_END_SITES[name]
            lines.extend(
                [f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET {e[0]:.5f} {e[1]:.5f} {e[2]:.5f}"]
            )
            lines.append(f"{pad}  }}")
        lines.append(f"{pad}}}")

    emit(children[None][0], 0)
    lines += ["MOTION", f"Frames: {frames}", "Frame Time: 0.0083333"]
    row = " ".join(["0.0", "16.5", "0.0"] + ["0.0"] * (channels - 3))
    lines += [row] * frames
    path.write_text("\n".join(lines) + "\n")
    return path
