"""Joint maps onto the canonical 22 joints: presets, detection, user JSON maps, and the real rigs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from core import bvh, rotations
from core import joint_maps as jm
from core.skeleton import FOOT_JOINTS, JOINT_INDEX, JOINT_NAMES, rest_positions

J = JOINT_INDEX


def _preset_names(jmap: jm.JointMap) -> list[str]:
    """Every source joint a preset's first alternatives use, plus what detect() requires."""
    names = list(jmap.required)
    for options in jmap.joints.values():
        names += [s for s in options[0] if s not in names]
    return names


def _swapped(jmap: jm.JointMap) -> jm.JointMap:
    data = jmap.to_dict()
    joints = data["joints"]
    for name in JOINT_NAMES:
        if name.startswith("left_"):
            right = "right_" + name[5:]
            joints[name], joints[right] = joints[right], joints[name]
    return jm.JointMap.from_dict(data)


# -- synthetic ------------------------------------------------------------------------------------


def test_apply_blends_source_positions():
    bn = jm.PRESETS["bandai-namco"]
    names = _preset_names(bn) + ["joint_Root"]
    rng = np.random.default_rng(0)
    src = rng.normal(size=(5, len(names), 3))
    out = bn.apply(src, names)
    assert out.shape == (5, 22, 3)
    at = {n: src[:, i] for i, n in enumerate(names)}
    np.testing.assert_allclose(out[:, J["pelvis"]], 0.73 * at["Hips"] + 0.27 * at["Spine"])
    np.testing.assert_allclose(out[:, J["spine2"]], 0.30 * at["Spine"] + 0.70 * at["Chest"])
    np.testing.assert_allclose(out[:, J["left_foot"]], at["Toes_L"])
    np.testing.assert_allclose(out[:, J["right_shoulder"]], at["UpperArm_R"])
    np.testing.assert_allclose(bn.apply(src[2], names), out[2])  # a single frame [J, 3]
    W = bn.weights(names)
    np.testing.assert_allclose(W.sum(axis=1), 1.0)


@pytest.mark.parametrize("key", sorted(jm.PRESETS))
@pytest.mark.parametrize("prefix", ["", "mixamorig:", "Armature|"])
def test_detect_every_preset(key, prefix):
    names = [prefix + n for n in _preset_names(jm.PRESETS[key])] + ["Extra_Bone", prefix + "Finger1"]
    found = jm.detect(names)
    assert found.name == key
    assert not found.missing(names)
    assert found.apply(np.zeros((1, len(names), 3)), names).shape == (1, 22, 3)


def test_detect_tells_cmu_bvh_from_mixamo():
    cmu = _preset_names(jm.PRESETS["cmu-bvh"]) + ["LHipJoint", "RHipJoint", "LeftFingerBase"]
    assert "Spine2" not in cmu
    assert jm.detect(cmu).name == "cmu-bvh"
    mixamo = [f"mixamorig:{n}" for n in _preset_names(jm.PRESETS["mixamo"])]
    assert jm.detect(mixamo).name == "mixamo"


def test_daz_foot_alternatives():
    daz = jm.PRESETS["daz"]
    base = [n for n in _preset_names(daz) if n not in ("lToe", "rToe")]
    assert "lFoot/end" not in base
    with_toes = base + ["lToe", "rToe"]
    W = daz.weights(with_toes)
    assert W[J["left_foot"], with_toes.index("lToe")] == 1.0
    with_end = base + ["lFoot/end", "rFoot/end"]
    assert daz.weights(with_end)[J["right_foot"], with_end.index("rFoot/end")] == 1.0
    with pytest.raises(jm.JointMapError, match=r"lToe \| lFoot/end"):
        daz.weights(base)


def test_detect_error_lists_what_is_missing():
    with pytest.raises(jm.JointMapError) as err:
        jm.detect(["Root", "Pelvis_bone", "Thigh.L", "Shin.L"])
    message = str(err.value)
    assert "no joint map fits" in message and "load_json" in message
    for key in jm.PRESETS:
        assert f"{key}: missing" in message
    assert "UpperLeg_L" in message  # names the joints a preset wanted


def _full_map_json(**overrides):
    joints = {name: f"src_{name}" for name in JOINT_NAMES}
    joints["spine2"] = {"src_spine1": 0.5, "src_spine3": 0.5}
    data = {"name": "my-rig", "joints": joints, "unit_scale": 0.01}
    data.update(overrides)
    return data


def test_load_json_map(tmp_path):
    path = tmp_path / "map.json"
    path.write_text(json.dumps(_full_map_json()))
    m = jm.load_json(path)
    assert m.name == "my-rig" and m.unit_scale == 0.01 and m.up_axis == "Y"
    names = [f"src_{n}" for n in JOINT_NAMES if n != "spine2"]
    pos = np.random.default_rng(1).normal(size=(3, len(names), 3))
    out = m.apply(pos, names)
    np.testing.assert_allclose(
        out[:, J["spine2"]], 0.5 * (pos[:, names.index("src_spine1")] + pos[:, names.index("src_spine3")])
    )
    np.testing.assert_allclose(out[:, J["head"]], pos[:, names.index("src_head")])
    # to_dict is what load_json reads.
    again = tmp_path / "again.json"
    again.write_text(json.dumps(m.to_dict()))
    assert jm.load_json(again) == m


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d["joints"].pop("left_wrist"), r"no source given for canonical joints \['left_wrist'\]"),
        (lambda d: d["joints"].update(left_wirst="x"), r"'left_wirst' \(did you mean 'left_wrist'\?\)"),
        (lambda d: d["joints"].update(spine2={"a": 0.5, "b": 0.3}), "sum to 0.8"),
        (lambda d: d["joints"].update(spine2={"a": 1.5, "b": -0.5}), "must be a number >= 0"),
        (lambda d: d["joints"].update(head=3), "expected a joint name"),
        (lambda d: d["joints"].update(head=[]), "empty list"),
        (lambda d: d.update(unit_scale=-1), "unit_scale"),
        (lambda d: d.update(unit_scale="cm"), "unit_scale"),
        (lambda d: d.update(up_axis="X"), "up_axis"),
        (lambda d: d.update(scale=2), "unknown keys"),
        (lambda d: d.pop("joints"), "'joints' must be an object"),
    ],
)
def test_load_json_validation(tmp_path, edit, message):
    data = _full_map_json()
    edit(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(jm.JointMapError, match=message):
        jm.load_json(path)


def test_load_json_invalid_json(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text('{"name": "x", "joints": {')
    with pytest.raises(jm.JointMapError, match="broken.json: not valid JSON"):
        jm.load_json(path)


@pytest.mark.parametrize("key", sorted(jm.PRESETS))
def test_presets_survive_their_json_form(key):
    preset = jm.PRESETS[key]
    assert jm.JointMap.from_dict(json.loads(json.dumps(preset.to_dict()))) == preset
    assert set(preset.joints) == set(JOINT_NAMES)


def test_z_up_source_and_unknown_unit():
    m = jm.JointMap.from_dict(_full_map_json(up_axis="Z", unit_scale=None))
    names = [f"src_{n}" for n in JOINT_NAMES] + ["src_spine1", "src_spine3"]
    names = list(dict.fromkeys(names))
    rest = rest_positions()  # model space, metres
    by_name = {f"src_{n}": rest[i] for i, n in enumerate(JOINT_NAMES)}
    # The same body in a Z-up source, 3.5 units per metre: source (x, y, z) = model (x, -z, y).
    src = np.array([[p[0], -p[2], p[1]] for p in (by_name[n] * 3.5 for n in names)])
    out = m.model_positions(src, names)
    expected = rest.copy()
    expected[J["spine2"]] = 0.5 * (rest[J["spine1"]] + rest[J["spine3"]])
    np.testing.assert_allclose(out / out[J["head"], 1] * expected[J["head"], 1], expected, atol=1e-12)
    assert jm.measure_height(out) == pytest.approx(jm.DEFAULT_HEIGHT)


def test_measure_height_does_not_depend_on_pose_or_orientation():
    rest = rest_positions()
    h = jm.measure_height(rest)
    assert 1.5 < h < 1.8
    # The same body lying on its back, or scaled, measures the same (or scaled).
    lying = rest @ rotations.euler_to_matrix(np.array([90.0, 0.0, 0.0]), "XYZ").T
    assert jm.measure_height(lying) == pytest.approx(h)
    assert jm.measure_height(rest[None].repeat(4, 0) * 100) == pytest.approx(100 * h)
    # Standing upright, the direct measure agrees with the bone-chain one.
    assert jm.standing_height(rest) == pytest.approx(h, rel=0.03)
    assert jm.standing_height(lying) < 0.5 * h


# -- the real rigs --------------------------------------------------------------------------------

# SMPL's trunk as fractions of the height from the hip-joint line to the neck (see joint_maps).
SMPL_TRUNK = {"pelvis": 0.15, "spine1": 0.33, "spine2": 0.56, "spine3": 0.64}

# (source, files, preset, standing frame, floor of the file's world in model metres or None)
SOURCES = {
    "bandai-namco": (
        [
            "bandai-namco/dataset-1/data/dataset-1_bow_active_001.bvh.gz",
            "bandai-namco/dataset-2/data/dataset-2_raise-up-both-hands_normal_001.bvh.gz",
        ],
        "bandai-namco",
        0,
        0.0,
    ),
    # Subject 7's trials begin with a T-pose frame.
    "cmu": (["cmu/subjects/007/007_10.bvh.gz", "cmu/subjects/001/001_01.bvh.gz"], "cmu-cc-base", 0, None),
    "salsa": (["cmu-salsa/60/60_01_scaled.bvh.gz", "cmu-salsa/61/61_01_scaled.bvh.gz"], "daz", 0, 0.0),
}


def _turn_to_face_z(frame: np.ndarray) -> np.ndarray:
    """Rotate one frame [22, 3] about Y (around the pelvis) so the hips face +Z."""
    across = frame[J["left_hip"]] - frame[J["right_hip"]]
    forward = np.cross(across, [0.0, 1.0, 0.0])
    yaw = np.arctan2(forward[0], forward[2])
    c, s = np.cos(-yaw), np.sin(-yaw)
    R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return (frame - frame[J["pelvis"]]) @ R.T


def _trunk_fractions(frame: np.ndarray) -> dict[str, float]:
    hip_line = 0.5 * (frame[J["left_hip"]] + frame[J["right_hip"]])
    up = frame[J["neck"]] - hip_line
    length = np.linalg.norm(up)
    return {k: float((frame[J[k]] - hip_line) @ up / length**2) for k in SMPL_TRUNK}


@pytest.mark.parametrize("source", sorted(SOURCES))
def test_real_rig_maps_to_a_standing_human(shared_data, source):
    files, preset, standing, floor = SOURCES[source]
    heights = []
    for rel in files:
        clip = bvh.read(shared_data / rel)
        jmap = jm.detect(clip)
        assert jmap.name == preset
        raw = jmap.apply(clip)
        pos = jmap.model_positions(clip)  # metres, Y up
        height = jm.measure_height(pos)
        raw_height = jm.measure_height(raw)
        heights.append(raw_height)
        frame = pos[standing]

        # Size: a known unit gives a human height; an unknown one is scaled to DEFAULT_HEIGHT.
        if jmap.unit_scale is not None:
            assert 1.4 < height < 2.0, f"{rel}: {height:.2f} m"
        else:
            assert height == pytest.approx(jm.DEFAULT_HEIGHT)
        # The direct measure of the upright frame agrees with the bone-chain measure.
        assert jm.standing_height(frame) == pytest.approx(height, rel=0.05)

        # Y up: the body is stacked the right way round.
        order = ["head", "neck", "spine3", "spine2", "spine1", "pelvis", "left_knee", "left_ankle"]
        ys = [frame[J[n]][1] for n in order]
        assert ys == sorted(ys, reverse=True), f"{rel}: {dict(zip(order, np.round(ys, 3)))}"
        assert frame[J["right_knee"], 1] > frame[J["right_ankle"], 1]

        # Feet on the floor: the lowest foot joint is a few centimetres above it.
        lowest = frame[list(FOOT_JOINTS), 1].min()
        ground = jm.floor_level(pos) if floor is None else floor
        assert ground - 0.02 < lowest < ground + 0.10, f"{rel}: lowest foot {lowest:.3f}, floor {ground:.3f}"

        # Left is +X when facing +Z, for the arms as well as the legs, and the toes agree.
        turned = _turn_to_face_z(frame)
        for name in ("left_hip", "left_shoulder", "left_elbow", "left_ankle"):
            assert turned[J[name], 0] > 0 > turned[J["right" + name[4:]], 0], f"{rel}: {name}"
        assert turned[J["left_collar"], 0] > turned[J["right_collar"], 0]  # collars are near the midline
        assert jm.facing_agreement(pos) > 0.8
        assert jm.facing_agreement(_swapped(jmap).model_positions(clip)) < -0.8

        # Trunk proportions match SMPL's, whatever the rig's own spine joints.
        for k, v in _trunk_fractions(frame).items():
            assert v == pytest.approx(SMPL_TRUNK[k], abs=0.04), f"{rel}: {k}"
        # Left and right legs and arms are the same length.
        for a, b in [("hip", "knee"), ("knee", "ankle"), ("shoulder", "elbow"), ("elbow", "wrist")]:
            left = np.linalg.norm(frame[J["left_" + a]] - frame[J["left_" + b]])
            right = np.linalg.norm(frame[J["right_" + a]] - frame[J["right_" + b]])
            assert left == pytest.approx(right, rel=0.05)
        agreement = jm.facing_agreement(pos)
        print(
            f"{source:13s} {rel.split('/')[-1]:52s} height {height:.3f} m (raw {raw_height:.3f} units), "
            f"lowest foot {lowest - ground:+.3f} m above floor, facing agreement {agreement:.3f}"
        )
    if source == "salsa":
        # Both partners were retargeted to the same bone lengths, and eye height is 1.2 units.
        assert heights[0] == pytest.approx(heights[1], rel=0.015)
        clip = bvh.read(shared_data / files[0])
        eye = clip.global_positions()[0, clip.index("leftEye"), 1]
        assert eye == pytest.approx(1.2, abs=0.05)
        assert 0.91 < eye / heights[0] < 0.97  # eye height is ~94% of stature


def test_cmu_t_pose_frame(shared_data):
    clip = bvh.read(shared_data / "cmu/subjects/007/007_10.bvh.gz")
    frame = jm.detect(clip).model_positions(clip)[0]
    for side in ("left", "right"):
        assert abs(frame[J[f"{side}_wrist"], 1] - frame[J[f"{side}_shoulder"], 1]) < 0.1
    span = frame[J["left_wrist"], 0] - frame[J["right_wrist"], 0]
    assert 1.1 < span < 1.8


@pytest.mark.parametrize("asf_names, preset", [(False, "cmu-bvh"), (True, "cmu-asf")])
def test_cmu_skeleton_with_zero_length_joints_is_detected_upright(tmp_path, asf_names, preset):
    """The file the add-on's CMU retarget test imports into Blender, read as data."""
    from addon_motions import write_cmu_bvh

    clip = bvh.read(write_cmu_bvh(tmp_path / "cmu.bvh", asf_names=asf_names))
    jmap = jm.detect(clip)
    assert jmap.name == preset
    frame = jmap.model_positions(clip)[0]
    trunk = [frame[J[j], 1] for j in ("pelvis", "spine1", "spine2", "spine3", "neck", "head")]
    assert np.all(np.diff(trunk) > 0.02), trunk
    assert frame[J["left_hip"], 0] > frame[J["right_hip"], 0]  # model space: +X is the body's left
