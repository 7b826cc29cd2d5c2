"""BVH motion files: read, write and forward kinematics, in pure numpy.

Written for the BVH found in the wild, not one exporter's dialect: ``.bvh`` or gzip-compressed
``.bvh.gz`` (detected by its magic bytes), any whitespace and line endings, any subset and order
of channels per joint, several roots, and End Sites kept so a written file matches its source.

Semantics (the ones Blender's importer and the common exporters agree on):

- the local rotation of a joint is the product of its rotation channels in the listed order,
  in degrees, intrinsic: ``Zrotation Xrotation Yrotation`` means ``R = Rz @ Rx @ Ry``;
- the local translation is the joint's OFFSET, except that position channels REPLACE the
  matching OFFSET components (Bandai-Namco puts 6 channels on every joint, and the OFFSET in
  such files is just one frame's value);
- global rotation = parent global rotation @ local rotation; global position = parent position +
  parent global rotation @ local translation.

Units and axes are whatever the file holds; mapping onto the canonical body (and metres) is the
job of :mod:`core.joint_maps`.
"""

from __future__ import annotations

import gzip
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .rotations import axis_components, compose_components, euler_components, matrix_to_euler, parse_order
from .skeleton import JOINT_NAMES, PARENTS, REST_OFFSETS

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
_AXIS = {"x": 0, "y": 1, "z": 2}


class BVHError(ValueError):
    """A BVH file that cannot be read, with a message that says where and why."""


def _channel_kind(channel: str) -> tuple[str, int]:
    """('position' | 'rotation' | 'other', axis) of a channel name, case-insensitively."""
    low = channel.lower()
    if len(low) > 1 and low[0] in _AXIS:
        if low[1:] == "position":
            return "position", _AXIS[low[0]]
        if low[1:] == "rotation":
            return "rotation", _AXIS[low[0]]
    return "other", -1


@dataclass
class Clip:
    """One BVH file: the skeleton and the raw motion values exactly as the file holds them.

    Joints are in file (depth-first) order, so ``parents[j] < j``; roots have parent -1.
    ``channels[j]`` lists joint j's channel names in file order and ``motion[:, k]`` holds the
    k-th channel of the file (joint 0's channels first). ``end_sites[j]`` is the End Site offset
    under joint j (the first, where a file has several).
    """

    names: list[str]
    parents: np.ndarray
    offsets: np.ndarray
    channels: list[list[str]]
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)
    frame_time: float = 1.0 / 30.0
    motion: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    def __post_init__(self) -> None:
        self.parents = np.asarray(self.parents, dtype=np.int64)
        self.offsets = np.asarray(self.offsets, dtype=np.float64).reshape(-1, 3)
        self.channels = [list(c) for c in self.channels]
        motion = np.asarray(self.motion, dtype=np.float64)
        if motion.size == 0:
            motion = np.zeros((motion.shape[0] if motion.ndim == 2 else 0, self.num_channels))
        elif motion.ndim == 1 and self.num_channels:
            motion = motion.reshape(-1, self.num_channels)
        if motion.ndim != 2 or motion.shape[1] != self.num_channels:
            raise BVHError(f"motion must be [frames, {self.num_channels} channels], got {motion.shape}")
        self.motion = motion
        self.end_sites = {
            int(j): np.asarray(o, dtype=np.float64).reshape(3) for j, o in self.end_sites.items()
        }
        n = len(self.names)
        if not (len(self.parents) == len(self.offsets) == len(self.channels) == n):
            raise BVHError("names, parents, offsets and channels must have one entry per joint")
        for j, p in enumerate(self.parents):
            if not (-1 <= p < j):
                raise BVHError(f"joint {j} ({self.names[j]}) has parent {p}; parents must come first")

    # -- sizes and lookup ------------------------------------------------------------------------

    @property
    def num_joints(self) -> int:
        return len(self.names)

    @property
    def num_channels(self) -> int:
        return sum(len(c) for c in self.channels)

    @property
    def num_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def channel_starts(self) -> np.ndarray:
        """Column of ``motion`` where each joint's channels begin, [J]."""
        counts = np.array([len(c) for c in self.channels], dtype=np.int64)
        return np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no joint named {name!r} in this clip") from None

    def children(self, joint: int) -> list[int]:
        return [int(c) for c in np.flatnonzero(self.parents == joint)]

    # -- forward kinematics ----------------------------------------------------------------------

    def _rotation_channels(self) -> list[list[tuple[int, int]]]:
        """Per joint, (motion column, axis) of each rotation channel in file order."""
        starts = self.channel_starts
        out = []
        for j, chans in enumerate(self.channels):
            kinds = [_channel_kind(c) for c in chans]
            out.append([(starts[j] + k, axis) for k, (kind, axis) in enumerate(kinds) if kind == "rotation"])
        return out

    def _local_rotation_components(self) -> np.ndarray:
        """Local rotations as components [3, 3, J, F] (each entry a contiguous [J, F] block).

        Joints whose rotation channels name three different axes (nearly every file) get the
        closed-form Euler matrix of their order, one batch per order; any other channel set is
        composed factor by factor.
        """
        F, J = self.num_frames, self.num_joints
        out = np.zeros((3, 3, J, F))
        for a in range(3):
            out[a, a] = 1.0
        rotation_columns = self._rotation_channels()
        groups: dict[tuple[int, ...], list[int]] = {}  # axis order -> joints; () for the odd ones
        for j, rots in enumerate(rotation_columns):
            axes = tuple(axis for _, axis in rots)
            if rots:
                groups.setdefault(axes if len(set(axes)) == 3 == len(axes) else (), []).append(j)
        for axes, joints in groups.items():
            if axes:
                cols = np.array([[c for c, _ in rotation_columns[j]] for j in joints])  # [n, 3]
                angles = np.deg2rad(self.motion.T[cols])  # [n, 3, F]
                out[:, :, joints] = euler_components(angles[:, 0], angles[:, 1], angles[:, 2], axes)
            else:
                for j in joints:
                    m = np.eye(3)[:, :, None].repeat(F, axis=2)
                    for col, axis in rotation_columns[j]:
                        m = compose_components(m, axis_components(np.deg2rad(self.motion[:, col]), axis))
                    out[:, :, j] = m
        return out

    def local_rotations(self) -> np.ndarray:
        """Local rotation matrices [F, J, 3, 3] from the rotation channels (identity where none)."""
        return np.ascontiguousarray(self._local_rotation_components().transpose(3, 2, 0, 1))

    def local_translations(self) -> np.ndarray:
        """Local translations [F, J, 3]: OFFSET with position channels replacing their components."""
        F = self.num_frames
        out = np.broadcast_to(self.offsets, (F, self.num_joints, 3)).copy()
        starts = self.channel_starts
        for j, chans in enumerate(self.channels):
            for k, c in enumerate(chans):
                kind, axis = _channel_kind(c)
                if kind == "position":
                    out[:, j, axis] = self.motion[:, starts[j] + k]
        return out

    def local_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """(local rotations [F, J, 3, 3], local translations [F, J, 3])."""
        return self.local_rotations(), self.local_translations()

    def _global_components(self) -> tuple[np.ndarray, np.ndarray]:
        """Forward kinematics on component-major arrays: rotations [3, 3, J, F], positions [3, J, F]."""
        rot = self._local_rotation_components()
        trans = np.ascontiguousarray(self.local_translations().transpose(2, 1, 0))
        grot = rot.copy()
        gpos = trans.copy()
        for level in _depth_levels(self.parents)[1:]:
            par = self.parents[level]
            gp = grot[:, :, par]  # [3, 3, n, F]
            t = trans[:, level]
            for a in range(3):
                gpos[a, level] = gpos[a, par] + gp[a, 0] * t[0] + gp[a, 1] * t[1] + gp[a, 2] * t[2]
            grot[:, :, level] = compose_components(gp, rot[:, :, level])
        return grot, gpos

    def global_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """(global rotations [F, J, 3, 3], global positions [F, J, 3]) by forward kinematics.

        Vectorised over frames, and over all joints at the same depth of the tree; the work is
        done on component-major arrays so every product is a plain elementwise numpy operation.
        """
        grot, gpos = self._global_components()
        return (
            np.ascontiguousarray(grot.transpose(3, 2, 0, 1)),
            np.ascontiguousarray(gpos.transpose(2, 1, 0)),
        )

    def global_positions(self) -> np.ndarray:
        """World positions of the joints, [F, J, 3], in file units."""
        return np.ascontiguousarray(self._global_components()[1].transpose(2, 1, 0))

    def global_rotations(self) -> np.ndarray:
        """World rotations of the joints, [F, J, 3, 3]."""
        return self.global_transforms()[0]

    def end_site_positions(self) -> dict[int, np.ndarray]:
        """World positions [F, 3] of each End Site, keyed by the joint it hangs from."""
        grot, gpos = self.global_transforms()
        return {j: gpos[:, j] + grot[:, j] @ off for j, off in self.end_sites.items()}

    # -- editing ---------------------------------------------------------------------------------

    def depth_first(self) -> Clip:
        """This clip with its joints in depth-first order (children by index), the order of a file.

        Returns ``self`` when the order already is depth-first; otherwise a copy with the joints,
        End Sites and motion columns permuted to match.
        """
        children = [[] for _ in self.names]
        for j, p in enumerate(self.parents):
            if p >= 0:
                children[p].append(j)
        order: list[int] = []
        stack = [int(r) for r in np.flatnonzero(self.parents < 0)][::-1]
        while stack:
            j = stack.pop()
            order.append(j)
            stack.extend(children[j][::-1])
        if order == list(range(self.num_joints)):
            return self
        new_index = {old: new for new, old in enumerate(order)}
        starts = self.channel_starts
        columns = [starts[j] + k for j in order for k in range(len(self.channels[j]))]
        return Clip(
            names=[self.names[j] for j in order],
            parents=np.array([-1 if self.parents[j] < 0 else new_index[int(self.parents[j])] for j in order]),
            offsets=self.offsets[order],
            channels=[list(self.channels[j]) for j in order],
            end_sites={new_index[j]: o.copy() for j, o in self.end_sites.items()},
            frame_time=self.frame_time,
            motion=self.motion[:, columns],
        )

    def with_frames(self, frames: slice | np.ndarray) -> Clip:
        """A copy that keeps only the given frames (a slice or an index array)."""
        return Clip(
            names=list(self.names),
            parents=self.parents.copy(),
            offsets=self.offsets.copy(),
            channels=[list(c) for c in self.channels],
            end_sites={j: o.copy() for j, o in self.end_sites.items()},
            frame_time=self.frame_time,
            motion=self.motion[frames].copy(),
        )


def _depth_levels(parents: np.ndarray) -> list[np.ndarray]:
    """Joint indices grouped by depth in the tree (roots first)."""
    depth = np.zeros(len(parents), dtype=np.int64)
    for j, p in enumerate(parents):
        depth[j] = 0 if p < 0 else depth[p] + 1
    return [np.flatnonzero(depth == d) for d in range(int(depth.max(initial=-1)) + 1)]


# -- reading -------------------------------------------------------------------------------------


def _read_text(path: Path) -> str:
    raw = path.read_bytes()
    if raw[:2] == b"\x1f\x8b":
        raw = gzip.decompress(raw)
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def _float(token: str, what: str) -> float:
    try:
        return float(token)
    except ValueError:
        raise BVHError(f"{what}: expected a number, found {token!r}") from None


def _parse_hierarchy(tokens: list[str], path: Path):
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[list[str]] = []
    end_sites: dict[int, np.ndarray] = {}
    stack: list[int] = []  # open joints; -2 marks an open End Site
    pos = 0

    def need(n: int, what: str) -> list[str]:
        if pos + n > len(tokens):
            raise BVHError(f"{path.name}: file ends inside the HIERARCHY ({what})")
        return tokens[pos : pos + n]

    while pos < len(tokens):
        tok = tokens[pos]
        key = tok.upper()
        if key in ("ROOT", "JOINT"):
            pos += 1
            start = pos
            while pos < len(tokens) and tokens[pos] != "{":
                pos += 1
            name = " ".join(tokens[start:pos])
            if not name:
                raise BVHError(f"{path.name}: {tok} without a name")
            if key == "JOINT" and not stack:
                raise BVHError(f"{path.name}: JOINT {name} outside any ROOT")
            if stack and stack[-1] == -2:
                raise BVHError(f"{path.name}: JOINT {name} inside an End Site")
            parents.append(stack[-1] if stack else -1)
            names.append(name)
            offsets.append([0.0, 0.0, 0.0])
            channels.append([])
            stack.append(len(names) - 1)
            pos += 1  # the "{"
        elif key == "END":
            need(2, "End Site")
            if not stack or stack[-1] < 0:
                raise BVHError(f"{path.name}: End Site outside a joint")
            owner = stack[-1]
            pos += 2  # "End" "Site"
            if pos >= len(tokens) or tokens[pos] != "{":
                raise BVHError(f"{path.name}: End Site of {names[owner]} is not followed by '{{'")
            pos += 1
            if pos < len(tokens) and tokens[pos].upper() == "OFFSET":
                vals = need(4, "End Site OFFSET")[1:]
                if owner not in end_sites:
                    end_sites[owner] = np.array(
                        [_float(v, f"End Site OFFSET of {names[owner]}") for v in vals]
                    )
                pos += 4
            elif owner not in end_sites:
                end_sites[owner] = np.zeros(3)
            stack.append(-2)
        elif key == "OFFSET":
            if not stack or stack[-1] < 0:
                raise BVHError(f"{path.name}: OFFSET outside a joint")
            vals = need(4, "OFFSET")[1:]
            offsets[stack[-1]] = [_float(v, f"OFFSET of {names[stack[-1]]}") for v in vals]
            pos += 4
        elif key == "CHANNELS":
            if not stack or stack[-1] < 0:
                raise BVHError(f"{path.name}: CHANNELS outside a joint")
            count_tok = need(2, "CHANNELS")[1]
            if not count_tok.isdigit():
                raise BVHError(f"{path.name}: CHANNELS of {names[stack[-1]]} has count {count_tok!r}")
            count = int(count_tok)
            channels[stack[-1]] = need(2 + count, "CHANNELS")[2:]
            pos += 2 + count
        elif tok == "}":
            if not stack:
                raise BVHError(f"{path.name}: unbalanced '}}' in the HIERARCHY")
            stack.pop()
            pos += 1
        elif tok == "{":
            raise BVHError(f"{path.name}: unexpected '{{' in the HIERARCHY")
        else:
            raise BVHError(f"{path.name}: unexpected {tok!r} in the HIERARCHY")
    if stack:
        raise BVHError(f"{path.name}: HIERARCHY ends with {len(stack)} unclosed '{{'")
    if not names:
        raise BVHError(f"{path.name}: no ROOT in the HIERARCHY")
    return names, parents, offsets, channels, end_sites


_FRAMES = re.compile(r"^\s*Frames\s*:?\s*(\S+)\s*$", re.IGNORECASE | re.MULTILINE)
_FRAME_TIME = re.compile(r"^\s*Frame\s*Time\s*:?\s*(\S+)\s*$", re.IGNORECASE | re.MULTILINE)


def read(path: str | Path, frame_time: float | None = None) -> Clip:
    """Read a ``.bvh`` or ``.bvh.gz`` file.

    ``frame_time`` (seconds) overrides the file's ``Frame Time`` header, for files known to lie.
    A ``Frames`` header that disagrees with the data is ignored with a warning (the data wins).
    """
    path = Path(path)
    text = _read_text(path)
    head, sep, tail = _split_motion(text)
    tokens = head.split()
    if not tokens or tokens[0].upper() != "HIERARCHY":
        raise BVHError(f"{path.name}: not a BVH file (it does not start with HIERARCHY)")
    if not sep:
        raise BVHError(f"{path.name}: no MOTION section")
    names, parents, offsets, channels, end_sites = _parse_hierarchy(tokens[1:], path)
    header_frames = header_time = None
    body_start = pos = 0
    for _ in range(10):  # the Frames / Frame Time lines, in either order
        end = tail.find("\n", pos)
        line = tail[pos : len(tail) if end < 0 else end]
        if m := _FRAMES.match(line):
            header_frames = m.group(1)
        elif m := _FRAME_TIME.match(line):
            header_time = m.group(1)
        elif line.strip():
            break
        pos = len(tail) if end < 0 else end + 1
        body_start = pos
    if frame_time is None:
        if header_time is None:
            raise BVHError(f"{path.name}: no 'Frame Time' line; pass frame_time=")
        frame_time = _float(header_time, f"{path.name}: Frame Time")
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise BVHError(f"{path.name}: frame time {frame_time} is not positive; pass frame_time=")
    num_channels = sum(len(c) for c in channels)
    values = _parse_numbers(tail[body_start:], path)
    if num_channels == 0:
        rows = int(header_frames) if header_frames and header_frames.isdigit() else 0
        motion = np.zeros((rows, 0))
    else:
        if values.size % num_channels:
            raise BVHError(
                f"{path.name}: MOTION has {values.size} values, not a whole number of frames of "
                f"{num_channels} channels"
            )
        motion = values.reshape(-1, num_channels)
    if header_frames is not None and header_frames.isdigit() and int(header_frames) != motion.shape[0]:
        warnings.warn(
            f"{path.name}: header says {header_frames} frames, data has {motion.shape[0]}; using the data",
            stacklevel=2,
        )
    return Clip(names, np.array(parents), np.array(offsets), channels, end_sites, float(frame_time), motion)


def _parse_numbers(body: str, path: Path) -> np.ndarray:
    """All whitespace-separated numbers of the MOTION body, fast, with a clear error on junk."""
    with warnings.catch_warnings():
        # numpy's text parser stops at the first bad token and only warns; make that an error.
        warnings.simplefilter("error", DeprecationWarning)
        try:
            return np.fromstring(body, dtype=np.float64, sep=" ")
        except (DeprecationWarning, ValueError):
            pass
    for token in body.split():
        try:
            float(token)
        except ValueError:
            raise BVHError(f"{path.name}: MOTION data holds {token!r}, which is not a number") from None
    return np.array(body.split(), dtype=np.float64)


def _split_motion(text: str) -> tuple[str, str, str]:
    m = re.search(r"(?im)^\s*MOTION\s*$", text)
    if m is None:
        return text, "", ""
    return text[: m.start()], "MOTION", text[m.end() :]


# -- writing -------------------------------------------------------------------------------------


def _fmt(values, decimals: int) -> str:
    return " ".join(f"{float(v):.{decimals}f}" for v in values)


def write(path: str | Path, clip: Clip, decimals: int = 6) -> Path:
    """Write ``clip`` as BVH (gzip-compressed when ``path`` ends in ``.gz``); returns the path.

    Values are written with ``decimals`` digits after the point, so reading the file back gives
    the clip to within half a unit of that digit. A clip whose joints are not in depth-first
    order (the only order BVH can hold) is written as :meth:`Clip.depth_first` reorders it.
    """
    path = Path(path)
    clip = clip.depth_first()
    out: list[str] = ["HIERARCHY"]
    children = [[] for _ in clip.names]
    for j, p in enumerate(clip.parents):
        if p >= 0:
            children[p].append(j)

    def emit(j: int, depth: int) -> None:
        ind = "\t" * depth
        out.append(f"{ind}{'ROOT' if clip.parents[j] < 0 else 'JOINT'} {clip.names[j]}")
        out.append(f"{ind}{{")
        out.append(f"{ind}\tOFFSET {_fmt(clip.offsets[j], decimals)}")
        out.append(f"{ind}\tCHANNELS {len(clip.channels[j])}{''.join(' ' + c for c in clip.channels[j])}")
        for c in children[j]:
            emit(c, depth + 1)
        if j in clip.end_sites:
            out.append(f"{ind}\tEnd Site")
            out.append(f"{ind}\t{{")
            out.append(f"{ind}\t\tOFFSET {_fmt(clip.end_sites[j], decimals)}")
            out.append(f"{ind}\t}}")
        out.append(f"{ind}}}")

    for root in np.flatnonzero(clip.parents < 0):
        emit(int(root), 0)
    out.append("MOTION")
    out.append(f"Frames: {clip.num_frames}")
    out.append(f"Frame Time: {clip.frame_time:.8f}")
    if clip.num_channels:
        row = " ".join([f"%.{decimals}f"] * clip.num_channels)
        out.extend(row % tuple(r) for r in clip.motion.tolist())
    data = "\n".join(out) + "\n"
    if path.suffix.lower() == ".gz":
        with gzip.open(path, "wt", encoding="utf-8", compresslevel=6) as f:
            f.write(data)
    else:
        path.write_text(data, encoding="utf-8")
    return path


# -- the canonical body as a clip ----------------------------------------------------------------


def canonical_clip(
    rotations: np.ndarray,
    root_translation: np.ndarray,
    offsets: np.ndarray = REST_OFFSETS,
    fps: float = 30.0,
    scale: float = 100.0,
    order: str = "ZXY",
    names: tuple[str, ...] = JOINT_NAMES,
) -> Clip:
    """A BVH clip of the canonical 22-joint body from model-space motion.

    ``rotations`` [F, 22, 3, 3] are local to the parent (joint 0: the pelvis in world),
    ``root_translation`` [F, 3] is the pelvis position and ``offsets`` [22, 3] the rest offsets, all
    in model space (Y up, metres). ``scale`` multiplies lengths (100: metres to centimetres, what
    most BVH tools expect). The pelvis gets 6 channels, every other joint 3, in ``order``.
    Leaves get an End Site continuing their incoming bone by half its length. The clip's joints
    are in depth-first (file) order, not the canonical order: look them up with ``clip.index``.
    """
    rotations = np.asarray(rotations, dtype=np.float64)
    root_translation = np.asarray(root_translation, dtype=np.float64)
    offsets = np.asarray(offsets, dtype=np.float64)
    F, J = rotations.shape[:2]
    if len(PARENTS) != J or rotations.shape[2:] != (3, 3):
        raise ValueError(f"rotations must be [F, {len(PARENTS)}, 3, 3], got {rotations.shape}")
    if root_translation.shape != (F, 3):
        raise ValueError(f"root_translation must be [{F}, 3], got {root_translation.shape}")
    parse_order(order)
    rot_channels = [f"{ax.upper()}rotation" for ax in order]
    channels = [list(POSITION_CHANNELS) + rot_channels] + [list(rot_channels) for _ in range(J - 1)]
    euler = matrix_to_euler(rotations, order)  # [F, J, 3]
    motion = np.concatenate([root_translation * scale, euler.reshape(F, J * 3)], axis=1)
    leaves = [j for j in range(J) if j not in PARENTS]
    end_sites = {j: 0.5 * offsets[j] * scale for j in leaves}
    clip_offsets = offsets * scale
    clip_offsets[0] = 0.0
    clip = Clip(list(names), np.array(PARENTS), clip_offsets, channels, end_sites, 1.0 / fps, motion)
    return clip.depth_first()
