"""BVH reader/writer and forward kinematics: synthetic files, real files, and Blender's importer."""

from __future__ import annotations

import gzip
import warnings

import numpy as np
import pytest

from core import bvh, rotations
from core.skeleton import JOINT_NAMES, PARENTS, REST_OFFSETS, model_to_blender

# A small rig exercising what real files do: 6 channels with positions on the root, a 3-channel
# joint in another order, a 6-channel child joint (positions replace its OFFSET), a joint with
# only one rotation channel, a joint with no channels, and End Sites.
SYNTHETIC = """HIERARCHY
ROOT Hips
{
\tOFFSET 0.0 90.0 0.0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Spine
\t{
\t\tOFFSET 0.0 10.0 0.0
\t\tCHANNELS 3 Xrotation Yrotation Zrotation
\t\tJOINT Head
\t\t{
\t\t\tOFFSET 5 5 5
\t\t\tCHANNELS 6 Xposition Yposition Zposition Yrotation Zrotation Xrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0.0 8.0 0.0
\t\t\t}
\t\t}
\t}
\tJOINT Leg
\t{
\t\tOFFSET 10.0 -5.0 0.0
\t\tCHANNELS 1 Yrotation
\t\tJOINT Knee
\t\t{
\t\t\tOFFSET 0.0 -40.0 0.0
\t\t\tCHANNELS 0
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0.0 -40.0 1.5
\t\t\t}
\t\t}
\t}
}
MOTION
Frames: 3
Frame Time: 0.0333333
1.0 90.0 2.0 0.0 0.0 0.0 10.0 20.0 30.0 0.0 12.0 0.0 5.0 0.0 0.0 45.0
1.5 91.0 2.5 90.0 0.0 0.0 -10.0 5.0 0.0 0.0 12.0 1.0 0.0 15.0 0.0 -30.0
2.0 92.0 3.0 45.0 30.0 -60.0 0.0 0.0 90.0 0.5 11.0 0.0 0.0 0.0 90.0 0.0
"""


def _write_text(path, text, crlf=False, gz=False):
    if crlf:
        text = text.replace("\n", "\r\n")
    data = text.encode()
    path.write_bytes(gzip.compress(data) if gz else data)
    return path


def _assert_same_clip(a: bvh.Clip, b: bvh.Clip, atol=1e-5):
    assert a.names == b.names
    np.testing.assert_array_equal(a.parents, b.parents)
    np.testing.assert_allclose(a.offsets, b.offsets, atol=atol)
    assert a.channels == b.channels
    assert sorted(a.end_sites) == sorted(b.end_sites)
    for j in a.end_sites:
        np.testing.assert_allclose(a.end_sites[j], b.end_sites[j], atol=atol)
    assert a.frame_time == pytest.approx(b.frame_time, abs=1e-7)
    np.testing.assert_allclose(a.motion, b.motion, atol=atol)


def _rot(axis: str, deg: float) -> np.ndarray:
    return rotations.euler_to_matrix(
        np.array([deg, 0.0, 0.0]), axis + {"X": "YZ", "Y": "ZX", "Z": "XY"}[axis]
    )


@pytest.mark.parametrize("crlf", [False, True])
@pytest.mark.parametrize("gz", [False, True])
def test_read_synthetic(tmp_path, crlf, gz):
    path = _write_text(tmp_path / ("rig.bvh.gz" if gz else "rig.bvh"), SYNTHETIC, crlf=crlf, gz=gz)
    clip = bvh.read(path)
    assert clip.names == ["Hips", "Spine", "Head", "Leg", "Knee"]
    np.testing.assert_array_equal(clip.parents, [-1, 0, 1, 0, 3])
    np.testing.assert_allclose(clip.offsets[3], [10.0, -5.0, 0.0])
    assert clip.channels[1] == ["Xrotation", "Yrotation", "Zrotation"]
    assert clip.channels[3] == ["Yrotation"] and clip.channels[4] == []
    assert clip.num_channels == 16 and clip.motion.shape == (3, 16) and clip.num_frames == 3
    np.testing.assert_array_equal(clip.channel_starts, [0, 6, 9, 15, 16])
    assert sorted(clip.end_sites) == [2, 4]
    np.testing.assert_allclose(clip.end_sites[4], [0.0, -40.0, 1.5])
    assert clip.frame_time == pytest.approx(0.0333333)
    assert clip.fps == pytest.approx(30.0, abs=1e-3)
    assert clip.motion[1, 15] == -30.0


def test_frame_time_override_and_bad_header(tmp_path):
    path = _write_text(tmp_path / "a.bvh", SYNTHETIC)
    assert bvh.read(path, frame_time=1 / 120).fps == pytest.approx(120.0)
    bad = _write_text(tmp_path / "b.bvh", SYNTHETIC.replace("Frame Time: 0.0333333", "Frame Time: 0"))
    with pytest.raises(bvh.BVHError, match="frame time"):
        bvh.read(bad)
    assert bvh.read(bad, frame_time=0.01).frame_time == 0.01


def test_tabs_and_odd_layout(tmp_path):
    # Tokens split by tabs and several spaces, a brace on the JOINT line, no blank-line discipline.
    text = SYNTHETIC.replace("\tJOINT Leg\n\t{", "\tJOINT   Leg {").replace("Frames: 3", "Frames:\t3")
    clip = bvh.read(_write_text(tmp_path / "c.bvh", text))
    assert clip.names[3] == "Leg" and clip.num_frames == 3


def test_frames_header_disagreeing_with_data_warns(tmp_path):
    path = _write_text(tmp_path / "d.bvh", SYNTHETIC.replace("Frames: 3", "Frames: 7"))
    with pytest.warns(UserWarning, match="header says 7 frames"):
        clip = bvh.read(path)
    assert clip.num_frames == 3


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda t: t.replace("MOTION", "MOTON"), "MOTION"),
        (lambda t: t.replace("HIERARCHY", "HIERARCH"), "HIERARCHY"),
        (
            lambda t: t.replace("\t\t\t\tOFFSET 0.0 8.0 0.0\n\t\t\t}", "\t\t\t\tOFFSET 0.0 8.0 0.0\n"),
            "unclosed",
        ),
        (lambda t: t.replace("1.0 90.0 2.0", "1.0 abc 2.0"), "not a number"),
        (lambda t: t.replace(" 45.0\n", "\n"), "whole number of frames"),
        (lambda t: t.replace("OFFSET 10.0 -5.0 0.0", "OFFSET 10.0 x 0.0"), "expected a number"),
    ],
)
def test_malformed_files_raise_clear_errors(tmp_path, edit, message):
    with pytest.raises(bvh.BVHError, match=message):
        bvh.read(_write_text(tmp_path / "e.bvh", edit(SYNTHETIC)))


def test_fk_hand_computed_chain(tmp_path):
    text = """HIERARCHY
ROOT a
{
 OFFSET 0 0 0
 CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation
 JOINT b
 {
  OFFSET 0 0 1
  CHANNELS 3 Zrotation Xrotation Yrotation
  JOINT c
  {
   OFFSET 0 1 0
   CHANNELS 3 Zrotation Xrotation Yrotation
   End Site
   {
    OFFSET 2 0 0
   }
  }
 }
}
MOTION
Frames: 2
Frame Time: 0.5
1 2 3 90 0 0 90 90 0 0 0 0
1 2 3 0 0 0 0 0 0 0 0 0
"""
    clip = bvh.read(_write_text(tmp_path / "chain.bvh", text))
    pos = clip.global_positions()
    # Frame 0: root at (1, 2, 3) turned 90 deg about Y, which sends +Z to +X: b = root + (1, 0, 0).
    # b's local rotation is Rz(90) @ Rx(90) (intrinsic, listed order): Rx(90) sends c's offset
    # +Y to +Z, Rz(90) keeps +Z, and the root's Ry(90) sends +Z to +X: c = b + (1, 0, 0).
    # (The other order, Rx @ Rz, would give c = b + (0, 0, 1).)
    np.testing.assert_allclose(pos[0], [[1, 2, 3], [2, 2, 3], [3, 2, 3]], atol=1e-12)
    np.testing.assert_allclose(pos[1], [[1, 2, 3], [1, 2, 4], [1, 3, 4]], atol=1e-12)
    R = clip.global_rotations()
    np.testing.assert_allclose(R[0, 1], _rot("Y", 90) @ _rot("Z", 90) @ _rot("X", 90), atol=1e-12)
    # The End Site of c continues along c's global frame: +X -> (Ry Rz Rx) (2, 0, 0) = (0, 2, 0).
    np.testing.assert_allclose(clip.end_site_positions()[2][0], [3, 4, 3], atol=1e-12)


def test_position_channels_replace_offset(tmp_path):
    clip = bvh.read(_write_text(tmp_path / "p.bvh", SYNTHETIC))
    trans = clip.local_translations()
    np.testing.assert_allclose(trans[:, 2], [[0, 12, 0], [0, 12, 1], [0.5, 11, 0]])
    np.testing.assert_allclose(trans[:, 3], np.broadcast_to([10, -5, 0], (3, 3)))  # no position channels
    # Frame 0: Hips unrotated, Spine rotated; Head = Spine + R_spine @ (0, 12, 0).
    pos = clip.global_positions()
    r_spine = _rot("X", 10) @ _rot("Y", 20) @ _rot("Z", 30)
    np.testing.assert_allclose(pos[0, 2], pos[0, 1] + r_spine @ [0, 12, 0], atol=1e-12)
    np.testing.assert_allclose(pos[0, 1], [1, 100, 2], atol=1e-12)


def test_fk_matches_per_frame_loop(tmp_path):
    """The vectorised FK against a plain per-frame, per-joint loop on the synthetic rig."""
    clip = bvh.read(_write_text(tmp_path / "f.bvh", SYNTHETIC))
    rot, trans = clip.local_transforms()
    grot, gpos = clip.global_transforms()
    for f in range(clip.num_frames):
        G, P = {}, {}
        for j, p in enumerate(clip.parents):
            local = np.eye(3)
            for k, c in enumerate(clip.channels[j]):
                if c.endswith("rotation"):
                    local = local @ _rot(c[0], clip.motion[f, clip.channel_starts[j] + k])
            np.testing.assert_allclose(rot[f, j], local, atol=1e-12)
            G[j] = local if p < 0 else G[p] @ local
            P[j] = trans[f, j] if p < 0 else P[p] + G[p] @ trans[f, j]
            np.testing.assert_allclose(grot[f, j], G[j], atol=1e-12)
            np.testing.assert_allclose(gpos[f, j], P[j], atol=1e-12)


@pytest.mark.parametrize("suffix", [".bvh", ".bvh.gz"])
def test_round_trip_synthetic(tmp_path, suffix):
    clip = bvh.read(_write_text(tmp_path / "g.bvh", SYNTHETIC, crlf=True))
    out = bvh.write(tmp_path / ("out" + suffix), clip)
    assert (out.read_bytes()[:2] == b"\x1f\x8b") == suffix.endswith(".gz")
    again = bvh.read(out)
    _assert_same_clip(clip, again)
    _assert_same_clip(again, bvh.read(bvh.write(tmp_path / ("out2" + suffix), again)), atol=0)


def test_round_trip_keeps_precision(tmp_path):
    rng = np.random.default_rng(0)
    clip = bvh.read(_write_text(tmp_path / "h.bvh", SYNTHETIC))
    clip.motion = rng.uniform(-180, 180, clip.motion.shape)
    again = bvh.read(bvh.write(tmp_path / "h2.bvh", clip))
    assert np.abs(again.motion - clip.motion).max() <= 5e-7
    np.testing.assert_allclose(again.global_positions(), clip.global_positions(), atol=1e-4)


def _random_rotations(rng, shape):
    q = rng.normal(size=shape + (4,))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def _canonical_fk(rotations, root, offsets):
    F, J = rotations.shape[:2]
    G = np.zeros_like(rotations)
    P = np.zeros((F, J, 3))
    for j, p in enumerate(PARENTS):
        if p < 0:
            G[:, j], P[:, j] = rotations[:, j], root
        else:
            G[:, j] = G[:, p] @ rotations[:, j]
            P[:, j] = P[:, p] + G[:, p] @ offsets[j]
    return P


def _canonical_motion(frames=12, seed=2):
    rng = np.random.default_rng(seed)
    rotations = _random_rotations(rng, (frames, 22))
    root = np.cumsum(rng.normal(0, 0.02, (frames, 3)), axis=0) + [0.3, 0.95, -0.2]
    return rotations, root


@pytest.mark.parametrize("order", ["ZXY", "XYZ", "ZYX"])
def test_canonical_clip_reproduces_fk(tmp_path, order):
    rotations, root = _canonical_motion()
    clip = bvh.canonical_clip(rotations, root, REST_OFFSETS, fps=30, scale=100.0, order=order)
    assert sorted(clip.names) == sorted(JOINT_NAMES) and clip.fps == pytest.approx(30.0)
    assert clip.names[0] == "pelvis" and clip.channels[0][:3] == list(bvh.POSITION_CHANNELS)
    assert all(c == [f"{a}rotation" for a in order] for c in clip.channels[1:])
    assert sorted(clip.names[j] for j in clip.end_sites) == sorted(
        JOINT_NAMES[j] for j in range(22) if j not in PARENTS
    )
    idx = [clip.index(n) for n in JOINT_NAMES]
    assert [JOINT_NAMES.index(clip.names[p]) if p >= 0 else -1 for p in clip.parents[idx]] == list(PARENTS)
    expected = _canonical_fk(rotations, root, REST_OFFSETS)
    np.testing.assert_allclose(clip.global_positions()[:, idx] / 100.0, expected, atol=1e-10)
    np.testing.assert_allclose(clip.global_rotations()[:, idx], _canonical_fk_rot(rotations), atol=1e-10)
    # And through a file: written to 6 decimals (of centimetres and degrees).
    again = bvh.read(bvh.write(tmp_path / "canon.bvh", clip))
    _assert_same_clip(clip, again)
    np.testing.assert_allclose(again.global_positions()[:, idx] / 100.0, expected, atol=1e-5)


def test_write_reorders_a_clip_that_is_not_depth_first(tmp_path):
    clip = bvh.read(_write_text(tmp_path / "o.bvh", SYNTHETIC))
    # Same rig listed breadth-first: Hips, Spine, Leg, Head, Knee.
    order = [0, 1, 3, 2, 4]
    cols = [clip.channel_starts[j] + k for j in order for k in range(len(clip.channels[j]))]
    shuffled = bvh.Clip(
        [clip.names[j] for j in order],
        [-1, 0, 0, 1, 2],
        clip.offsets[order],
        [clip.channels[j] for j in order],
        {3: clip.end_sites[2], 4: clip.end_sites[4]},
        clip.frame_time,
        clip.motion[:, cols],
    )
    _assert_same_clip(bvh.read(bvh.write(tmp_path / "o2.bvh", shuffled)), clip)


def _canonical_fk_rot(rotations):
    G = np.zeros_like(rotations)
    for j, p in enumerate(PARENTS):
        G[:, j] = rotations[:, j] if p < 0 else G[:, p] @ rotations[:, j]
    return G


def test_canonical_clip_rejects_bad_shapes():
    rotations, root = _canonical_motion(frames=3)
    with pytest.raises(ValueError, match="rotations"):
        bvh.canonical_clip(rotations[:, :21], root)
    with pytest.raises(ValueError, match="root_translation"):
        bvh.canonical_clip(rotations, root[:2])
    with pytest.raises(ValueError, match="permutation"):
        bvh.canonical_clip(rotations, root, order="ZZY")


REAL_FILES = [
    "bandai-namco/dataset-1/data/dataset-1_bow_active_001.bvh.gz",
    "cmu/subjects/001/001_01.bvh.gz",
    "cmu-salsa/60/60_01_scaled.bvh.gz",
]


@pytest.mark.parametrize("rel", REAL_FILES)
def test_real_files_round_trip(shared_data, tmp_path, rel):
    clip = bvh.read(shared_data / rel)
    assert clip.num_frames > 100 and np.isfinite(clip.motion).all()
    short = clip.with_frames(slice(0, 40))
    again = bvh.read(bvh.write(tmp_path / "real.bvh.gz", short))
    _assert_same_clip(short, again)
    scale = np.abs(short.global_positions()).max()
    np.testing.assert_allclose(again.global_positions(), short.global_positions(), atol=1e-5 * scale)


def test_real_files_facts(shared_data):
    bn = bvh.read(shared_data / REAL_FILES[0])
    assert all(len(c) == 6 for c in bn.channels) and bn.fps == pytest.approx(30.0, abs=1e-3)
    # joint_Root stays at the origin; Hips' position channels (not its OFFSET) place the body.
    pos = bn.global_positions()
    np.testing.assert_allclose(pos[:, 0], 0.0, atol=1e-9)
    np.testing.assert_allclose(pos[:, 1], bn.motion[:, 6:9], atol=1e-9)
    salsa = bvh.read(shared_data / REAL_FILES[2])
    assert salsa.channels[0][3:] == ["Zrotation", "Yrotation", "Xrotation"]
    assert salsa.channels[1] == ["Zrotation", "Xrotation", "Yrotation"]
    assert salsa.fps == pytest.approx(120.0, abs=0.01)
    cmu = bvh.read(shared_data / REAL_FILES[1])
    assert cmu.num_joints == 100 and cmu.fps == pytest.approx(60.0, abs=0.01)


# -- Blender's own importer ------------------------------------------------------------------------


def _blender_heads(path, frames, global_scale):
    """Import ``path`` with Blender's BVH importer and return world bone heads [len(frames), J, 3]."""
    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        bpy.ops.import_anim.bvh(
            filepath=str(path), global_scale=global_scale, frame_start=1, axis_forward="-Z", axis_up="Y"
        )
    arm = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    out = {}
    for f in frames:
        bpy.context.scene.frame_set(f + 1)  # file frame 0 lands on frame_start
        ev = arm.evaluated_get(bpy.context.evaluated_depsgraph_get())
        mw = np.array(ev.matrix_world)
        out[f] = {pb.name: mw[:3, :3] @ np.array(pb.head) + mw[:3, 3] for pb in ev.pose.bones}
    return out


@pytest.mark.bpy
def test_blender_imports_canonical_clip_like_our_fk(tmp_path):
    rotations, root = _canonical_motion(frames=8, seed=3)
    clip = bvh.canonical_clip(rotations, root, REST_OFFSETS, fps=30, scale=100.0, order="ZXY")
    path = bvh.write(tmp_path / "canonical.bvh", clip)
    frames = [0, 3, 7]
    heads = _blender_heads(path, frames, global_scale=0.01)
    expected = model_to_blender(_canonical_fk(rotations, root, REST_OFFSETS))  # metres, Blender Z up
    for f in frames:
        got = np.array([heads[f][n] for n in JOINT_NAMES])
        np.testing.assert_allclose(got, expected[f], atol=1e-4)


@pytest.mark.bpy
@pytest.mark.parametrize("rel", REAL_FILES)
def test_blender_imports_real_files_like_our_fk(shared_data, tmp_path, rel):
    clip = bvh.read(shared_data / rel).with_frames(slice(0, 6))
    path = bvh.write(tmp_path / "real.bvh", clip)
    heads = _blender_heads(path, [0, 5], global_scale=1.0)
    expected = model_to_blender(clip.global_positions())
    scale = np.abs(expected).max()
    for f in (0, 5):
        got = np.array([heads[f][n] for n in clip.names])
        np.testing.assert_allclose(got, expected[f], atol=2e-6 * scale)
