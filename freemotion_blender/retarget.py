"""Retargeting: a generated person's joints onto any rig's bones, as pose-bone rotation tracks.

The solver works on plain arrays read once from the armature's rest data (:func:`read_rest`), so
everything after that is numpy. Its method, per mapped bone, in Blender world space:

1. A static rest alignment ``Q`` takes the rig's rest bone onto the canonical T-pose bone (the
   shortest arc from the rig's rest direction, carried by its parent's alignment; for the pelvis
   and the chest a two-vector frame: up the spine and across the hips or the collars). This is
   computed once, so a rig whose rest pose is far from a T-pose never flips from frame to frame.
2. The generated local rotations give the model's delta ``Dm`` from its T-pose; ``Dm Q`` is the
   bone's first guess, carrying the generated twist.
3. A swing ``S`` per frame makes the bone's direction match the generated parent->child direction
   exactly (the pelvis and chest take their whole frame from the generated joints); the correction
   is carried down to the bone's children, so a local rotation stays as close to the generated
   one as the directions allow. Canonical joints a map leaves out are composed through: a bone
   points at its nearest mapped descendant.

For the add-on's own rig (built from the motion's offsets) ``Q`` and ``S`` are the identity and the
local rotations are the generated ones exactly, so FK reproduces the generated joints.

The pelvis bone also gets a location track: the generated mid-hip point, scaled about the first
frame's ground point by the ratio of the rig's leg length to the motion's, plus the rig's own
offset from its mid-hips to its root bone carried by the pelvis rotation (heading included). The
whole body is then raised or lowered so that the rig stands on its floor, the height of its object:
on the frames a foot is down, the rig's own foot bones, posed, stand on it as they stand on their
soles at rest (:func:`_floor_lift`; the rig's foot shape is not the model's).

Foot planting (core.planting) runs again on the scaled targets before the directions are matched,
so a motion that did not come planted from core is planted on the rig too; with planting on, the
legs reach the target ankles by two-bone IK on the rig's own thigh and shin (:func:`_reach_ankles`),
so a planted foot stays planted on a rig of other proportions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import bone_maps
from ._core import load, skeleton
from .rig_rest import LEAF_DIRECTIONS, TAIL_JOINT

rotations = load("rotations")
planting = load("planting")
LEGS = planting.LEGS
ANKLE_CONTACT_CHANNELS = planting.ANKLE_CONTACT_CHANNELS
CONTACT_THRESHOLD = planting.CONTACT_THRESHOLD
plant_positions = planting.plant_positions
two_bone_ik = planting.two_bone_ik
contact_spans = planting.contact_spans

NUM_JOINTS = skeleton.NUM_JOINTS
PARENTS = skeleton.PARENTS
JOINT_NAMES = skeleton.JOINT_NAMES
J = skeleton.JOINT_INDEX
M2B = skeleton.MODEL_TO_BLENDER


@dataclass
class RestPose:
    """An armature's rest data as arrays: armature-space heads/tails [B, 3], rest rotations
    [B, 3, 3] (bone.matrix_local), Blender parents (-1: none), the object's world matrix [4, 4]."""

    names: list[str]
    parents: np.ndarray
    heads: np.ndarray
    tails: np.ndarray
    matrices: np.ndarray
    world: np.ndarray
    constrained: np.ndarray  # [B] bool: the pose bone has constraints

    def index(self, name: str) -> int:
        return self.names.index(name)


@dataclass
class Channels:
    """What :func:`solve` gives the keyframe writer, at the motion's frame rate.

    ``rotations``: bone -> [F, 4] quaternions (w, x, y, z) in pose-bone local space (relative to
    the bone's rest in its parent's space, i.e. ``pose_bone.rotation_quaternion``);
    ``root_location``: [F, 3] ``pose_bone.location`` of ``root_bone``; ``rest_bones``: unmapped,
    unconstrained bones between the mapped ones, which the solve assumes at rest (keyed so);
    ``properties``: (bone, custom property) -> constant value, from the bone map.
    """

    rotations: dict[str, np.ndarray]
    root_bone: str
    root_location: np.ndarray
    rest_bones: tuple[str, ...] = ()
    properties: dict[tuple[str, str], float] = field(default_factory=dict)
    fps: float = 30.0
    scale: float = 1.0

    @property
    def frames(self) -> int:
        return int(self.root_location.shape[0])


def read_rest(armature) -> RestPose:
    """The rest arrays of an armature object (bpy.types.Object of type ARMATURE)."""
    if getattr(armature, "type", None) != "ARMATURE":
        raise bone_maps.BoneMapError(f"'{getattr(armature, 'name', armature)}' is not an armature")
    bones = armature.data.bones
    names = [b.name for b in bones]
    index = {n: i for i, n in enumerate(names)}
    n = len(bones)
    heads = np.empty(n * 3)
    tails = np.empty(n * 3)
    matrices = np.empty(n * 16)
    bones.foreach_get("head_local", heads)
    bones.foreach_get("tail_local", tails)
    bones.foreach_get("matrix_local", matrices)
    # foreach_get flattens matrices column by column.
    matrices = matrices.reshape(n, 4, 4).transpose(0, 2, 1)[:, :3, :3]
    parents = np.array([index[b.parent.name] if b.parent else -1 for b in bones], dtype=np.int64)
    constrained = np.array([len(armature.pose.bones[name].constraints) > 0 for name in names], dtype=bool)
    world = np.array(armature.matrix_world, dtype=np.float64)
    return RestPose(names, parents, heads.reshape(n, 3), tails.reshape(n, 3), matrices, world, constrained)


def solve(
    armature,
    motion,
    bone_map: bone_maps.BoneMap,
    *,
    plant_feet: bool = True,
    scale: float | None = None,
    lift: np.ndarray | None = None,
) -> Channels:
    """Pose tracks that make ``armature`` (a bpy armature object) perform ``motion``
    (core.scene.PersonMotion) through ``bone_map``. ``scale`` overrides the leg-length ratio;
    ``lift`` [F] raises the body above the rig's floor on each frame (the ground it walks on)."""
    bone_maps.validate(bone_map, armature)
    return solve_rest(read_rest(armature), motion, bone_map, plant_feet=plant_feet, scale=scale, lift=lift)


# ---------------------------------------------------------------------------------------------
# The solve on arrays


def _next_mapped(j: int, mapped: dict[int, int]) -> list[int]:
    """The nearest mapped joints below j on every branch of the canonical tree."""
    out = []
    for c in skeleton.CHILDREN[j]:
        out.extend([c] if c in mapped else _next_mapped(c, mapped))
    return out


def _mapped_parent(j: int, mapped: dict[int, int]) -> int:
    p = PARENTS[j]
    while p >= 0 and p not in mapped:
        p = PARENTS[p]
    return p


def _side(j: int) -> str:
    name = JOINT_NAMES[j]
    return "left" if name.startswith("left_") else "right" if name.startswith("right_") else "center"


def _branch(children: list[int]) -> tuple[int, int, int] | None:
    """(primary, left, right) for a joint whose mapped children include a centre bone and a
    left/right pair; None for a chain joint."""
    centre = [c for c in children if _side(c) == "center"]
    left = [c for c in children if _side(c) == "left"]
    right = [c for c in children if _side(c) == "right"]
    if centre and left and right:
        return centre[0], left[0], right[0]
    return None


def _zero_length_tolerance(heads: np.ndarray, mapped: dict[int, int]) -> float:
    """Distance under which two mapped joints of a rig are one point: a thousandth of its legs."""
    legs = [np.linalg.norm(heads[mapped[a]] - heads[mapped[h]]) for h, _, a, _ in LEGS]
    return 1e-3 * float(np.mean(legs))


def _reach_ankles(
    aims: np.ndarray, targets: np.ndarray, heads: np.ndarray, mapped: dict[int, int], pelvis: np.ndarray
) -> None:
    """Aim each leg so that the rig's ankle lands on the target ankle: the rig's hip goes where
    its pelvis takes it, the knee is solved by two-bone IK on the rig's own thigh and shin, bent
    as the generated knee is. Where the rig's proportions differ from the model's, matching bone
    directions alone would let a planted foot slide."""
    mid_rest = 0.5 * (heads[mapped[J["left_hip"]]] + heads[mapped[J["right_hip"]]])
    mid_target = 0.5 * (targets[:, J["left_hip"]] + targets[:, J["right_hip"]])
    across = targets[:, J["left_hip"]] - targets[:, J["right_hip"]]
    forward = np.cross(across, [0.0, 0.0, 1.0])  # Blender: -Y forward, left along +X
    for hip, knee, ankle, _ in LEGS:
        H = mid_target + (pelvis @ (heads[mapped[hip]] - mid_rest)[:, None])[..., 0]
        l1 = float(np.linalg.norm(heads[mapped[knee]] - heads[mapped[hip]]))
        l2 = float(np.linalg.norm(heads[mapped[ankle]] - heads[mapped[knee]]))
        bend = targets[:, knee] - targets[:, hip]
        aims[:, hip] = H
        aims[:, knee], aims[:, ankle] = two_bone_ik(H, targets[:, ankle], l1, l2, bend, forward)


def _foot_bones(rest: RestPose, mapped: dict[int, int]) -> list[list[int]]:
    """Per leg, the rig's ankle bone and every bone below it (toes, toe ends, helpers)."""
    out = []
    for _, _, ankle, _ in LEGS:
        bones, frontier = {mapped[ankle]}, {mapped[ankle]}
        while frontier:
            frontier = {b for b, p in enumerate(rest.parents) if p in frontier}
            bones |= frontier
        out.append(sorted(bones))
    return out


def _floor_lift(rest: RestPose, heads_w, tails_w, mapped: dict[int, int], D, targets, motion) -> float:
    """The height to add to the whole body so that the rig stands on its floor: the floor is
    where the rig stands (its object's height); on the frames a foot is down, the lowest point of
    the rig's own foot bones, posed and hung from the generated ankle (before planting, whose
    stretched legs may lift it), sits (on the median frame) as
    high above it as it does above the rig's soles at rest. The rig's foot shape (ankle height,
    toe length) is not the model's, so it is measured on the rig."""
    owner = {b: j for j, b in mapped.items()}
    lowest, rest_lowest = [], []
    for (_, _, ankle, _), bones in zip(LEGS, _foot_bones(rest, mapped), strict=True):
        heads = {ankle: targets[:, ankle, 2]}
        points = []
        for b in bones:  # parents before children (Blender lists bones so)
            up = b
            while up not in owner:
                up = rest.parents[up]
            j = owner[up]
            if j not in heads:
                p = _mapped_parent(j, mapped)
                heads[j] = heads[p] + (D[p] @ (heads_w[mapped[j]] - heads_w[mapped[p]]))[:, 2]
            for x in (heads_w[b], tails_w[b]):
                points.append(heads[j] + (D[j] @ (x - heads_w[mapped[j]]))[:, 2])
        lowest.append(np.min(points, axis=0))
        rest_lowest.append(min(heads_w[bones, 2].min(), tails_w[bones, 2].min()))
    clearance = min(rest_lowest) - _rest_sole(rest, heads_w, tails_w, mapped)
    lowest = np.stack(lowest, -1)
    contacts = getattr(motion, "contacts", None)
    down = None
    if contacts is not None:
        c = np.asarray(contacts)[: len(lowest)]
        down = np.stack([c[:, ch] > CONTACT_THRESHOLD for ch in ANKLE_CONTACT_CHANNELS], -1)
        lowest = lowest[: len(down)]
    on_floor = lowest[down] if down is not None and down.any() else np.percentile(lowest.min(-1), 10.0)
    return float(rest.world[2, 3] + clearance - np.median(on_floor))


def _rest_sole(rest: RestPose, heads_w: np.ndarray, tails_w: np.ndarray, mapped: dict[int, int]) -> float:
    """World height of the rig's soles at rest: the lowest point of its foot bones, or the
    object's origin where the rest feet stand just above it (a skinned rig's toe joints sit a
    little above the mesh's soles, and it stands on its origin)."""
    feet = sorted(b for bones in _foot_bones(rest, mapped) for b in bones)
    lowest = float(min(heads_w[feet, 2].min(), tails_w[feet, 2].min()))
    origin = float(rest.world[2, 3])
    legs = np.mean([np.linalg.norm(heads_w[mapped[a]] - heads_w[mapped[h]]) for h, _, a, _ in LEGS])
    return origin if 0.0 <= lowest - origin <= 0.05 * legs else lowest


def _check_hierarchy(rest: RestPose, mapped: dict[int, int]) -> None:
    """BoneMapError unless every mapped bone lies below the bone of its nearest mapped joint above
    (or below a constrained bone, which may follow it): the solver composes rotations down the
    canonical hierarchy, so the rig's must agree."""
    for j, b in mapped.items():
        parent = _mapped_parent(j, mapped)
        if parent < 0:
            continue
        p = rest.parents[b]
        while p >= 0 and p != mapped[parent] and not rest.constrained[p]:
            p = rest.parents[p]  # a constrained bone on the way may follow the parent (Rigify's ORG-)
        if p < 0:
            raise bone_maps.BoneMapError(
                f"bone '{rest.names[b]}' ({JOINT_NAMES[j]}) is not a child of '{rest.names[mapped[parent]]}' "
                f"({JOINT_NAMES[parent]}) in the rig; check the bone map"
            )


def solve_rest(
    rest: RestPose,
    motion,
    bone_map: bone_maps.BoneMap,
    *,
    plant_feet: bool = True,
    scale: float | None = None,
    lift: np.ndarray | None = None,
) -> Channels:
    """:func:`solve` on arrays already read by :func:`read_rest`."""
    positions = np.asarray(motion.positions, dtype=np.float64)
    model_rot = np.asarray(motion.rotations, dtype=np.float64)
    offsets = np.asarray(motion.offsets, dtype=np.float64)
    F = positions.shape[0]
    mapped = {J[j]: rest.index(b) for j, b in bone_map.bones.items()}
    _check_hierarchy(rest, mapped)

    world_rot, _ = rotations.polar_rotation(rest.world[:3, :3])
    heads_w = rest.heads @ rest.world[:3, :3].T + rest.world[:3, 3]
    tails_w = rest.tails @ rest.world[:3, :3].T + rest.world[:3, 3]

    def head(j: int) -> np.ndarray:
        return heads_w[mapped[j]]

    reach = _zero_length_tolerance(heads_w, mapped)

    def point(j: int) -> np.ndarray:
        """Where the rig has joint j, seen from the joint above: its head, or its tail when the
        head sits on the mapped parent's head (BVH rigs' zero-length joints, such as CMU's
        LowerBack, Neck and Shoulders), where a direction from the parent would be undefined."""
        parent = _mapped_parent(j, mapped)
        if parent >= 0 and np.linalg.norm(head(j) - head(parent)) < reach:
            return tails_w[mapped[j]]
        return head(j)

    # Scale: the rig's leg length over the motion's, about the first frame's ground point.
    if scale is None:
        rig_leg = np.mean(
            [np.linalg.norm(head(k) - head(h)) + np.linalg.norm(head(a) - head(k)) for h, k, a, _ in LEGS]
        )
        motion_leg = np.mean([np.linalg.norm(offsets[k]) + np.linalg.norm(offsets[a]) for _, k, a, _ in LEGS])
        scale = float(rig_leg / motion_leg)
    ground0 = positions[0, 0] * np.array([1.0, 0.0, 1.0])
    targets = (positions - ground0) * scale + ground0
    generated_b = skeleton.model_to_blender(targets)  # before planting: where the floor is read
    if plant_feet and getattr(motion, "contacts", None) is not None:
        targets = plant_positions(targets, motion.contacts)
    targets_b = skeleton.model_to_blender(targets)  # [F, 22, 3] Blender world
    canon_b = skeleton.model_to_blender(skeleton.rest_positions(offsets))

    # The model's world deltas from its T-pose, in Blender axes: M2B W M2B^T.
    W = np.empty_like(model_rot)
    W[:, 0] = model_rot[:, 0]
    for j in range(1, NUM_JOINTS):
        W[:, j] = W[:, PARENTS[j]] @ model_rot[:, j]
    Dm = M2B @ W @ M2B.T

    eye = np.broadcast_to(np.eye(3), (F, 3, 3))
    aims = targets_b.copy()  # where each bone points: the targets, the legs' IK knees and ankles
    Q: dict[int, np.ndarray] = {}
    D: dict[int, np.ndarray] = {}
    E: dict[int, np.ndarray] = {}  # D (Dm Q)^T: the correction carried to the children
    for j in range(NUM_JOINTS):
        if j not in mapped:
            continue
        parent = _mapped_parent(j, mapped)
        Q_parent = Q[parent] if parent >= 0 else np.eye(3)
        E_parent = E[parent] if parent >= 0 else eye
        children = _next_mapped(j, mapped)
        branch = _branch(children)
        if branch is not None:
            primary, left, right = branch
            rest_frame = rotations.frame_from_vectors(point(primary) - head(j), point(left) - point(right))
            canon_frame = rotations.frame_from_vectors(
                canon_b[primary] - canon_b[j], canon_b[left] - canon_b[right]
            )
            Q[j] = canon_frame @ rest_frame.T
            target_frame = rotations.frame_from_vectors(
                targets_b[:, primary] - targets_b[:, j], targets_b[:, left] - targets_b[:, right]
            )
            D[j] = target_frame @ rest_frame.T
            if j == J["pelvis"] and plant_feet:
                _reach_ankles(aims, targets_b, heads_w, mapped, D[j])
        else:
            if children:
                # Chain bone: point at the nearest mapped joint below.
                child = children[0]
                rest_dir = point(child) - head(j)
                canon_dir = canon_b[child] - canon_b[j]
            else:
                # Leaf: the bone's own axis, against the canonical bone (or leaf direction).
                rest_dir = tails_w[mapped[j]] - heads_w[mapped[j]]
                if j in TAIL_JOINT:
                    canon_dir = canon_b[TAIL_JOINT[j]] - canon_b[j]
                else:
                    canon_dir = M2B @ np.asarray(LEAF_DIRECTIONS[j])
            Q[j] = rotations.shortest_arc(Q_parent @ rest_dir, canon_dir) @ Q_parent
            guess = E_parent @ Dm[:, j] @ Q[j]
            if children:
                swing = rotations.shortest_arc(guess @ rest_dir, aims[:, child] - aims[:, j])
                D[j] = swing @ guess
            else:
                D[j] = guess
        E[j] = D[j] @ np.swapaxes(Dm[:, j] @ Q[j], -1, -2)

    # Pose-bone local rotations: L = B^T Dp^T D B in armature space (D_arm = R^T D_world R).
    out: dict[str, np.ndarray] = {}
    for j, b in mapped.items():
        parent = _mapped_parent(j, mapped)
        D_arm = world_rot.T @ D[j] @ world_rot
        Dp_arm = world_rot.T @ D[parent] @ world_rot if parent >= 0 else eye
        B = rest.matrices[b]
        local = B.T @ np.swapaxes(Dp_arm, -1, -2) @ D_arm @ B
        out[rest.names[b]] = rotations.continuous_quaternions(rotations.matrix_to_quaternion(local))

    # Root location: the mid-hips target plus the rig's rest offset mid-hips -> root head.
    pelvis, lhip, rhip = J["pelvis"], J["left_hip"], J["right_hip"]
    root = mapped[pelvis]
    mid_target = 0.5 * (targets_b[:, lhip] + targets_b[:, rhip])
    mid_rest = 0.5 * (head(lhip) + head(rhip))
    root_world = mid_target + D[pelvis] @ (heads_w[root] - mid_rest)
    root_world[:, 2] += _floor_lift(rest, heads_w, tails_w, mapped, D, generated_b, motion)
    if lift is not None:
        root_world[:, 2] += np.asarray(lift, dtype=np.float64)[:F]
    world_inv = np.linalg.inv(rest.world)
    root_arm = root_world @ world_inv[:3, :3].T + world_inv[:3, 3]
    location = (root_arm - rest.heads[root]) @ rest.matrices[root]  # B^T (x - head) per row

    mapped_bones = set(mapped.values())
    between = set()
    for b in mapped_bones:
        p = rest.parents[b]
        while p >= 0:
            if p not in mapped_bones and not rest.constrained[p]:
                between.add(p)
            p = rest.parents[p]
    return Channels(
        rotations=out,
        root_bone=rest.names[root],
        root_location=location,
        rest_bones=tuple(rest.names[b] for b in sorted(between)),
        properties=dict(bone_map.properties),
        fps=float(getattr(motion, "fps", 30)),
        scale=scale,
    )
