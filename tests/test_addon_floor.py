"""Keyed rigs stand on their floor and hold planted feet, on a real generation of the default model.

One short walk from the committed default checkpoint (generated in a subprocess without bpy, as
the add-on's worker would hand it over) is keyed onto every kind of rig the add-on meets: its own,
a generated Rigify rig, a Mixamo-style rig, and Bandai-Namco and CMU rigs made by Blender's BVH
importer. Measured on the rig as Blender evaluates it (pose bones after ``frame_set``), at 30 fps:
the lowest point of each foot on its contact frames against the floor (the armature object's
height), the largest one-frame ankle move while a foot is planted, and the median planted slide.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
from addon_rigs import make_rig  # noqa: E402

from core.scene import PersonMotion  # noqa: E402
from freemotion_blender import bone_maps, keyframes, retarget  # noqa: E402

pytestmark = [pytest.mark.bpy, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[1]
WEIGHTS = REPO / "core" / "weights" / "freemotion_default.safetensors"
GENERATE = """
import sys
import numpy as np
from core.generate import get_generator
from core.scene import PersonSpec, SamplerSettings, SceneRequest
request = SceneRequest([PersonSpec("a person walks forward", 75)], "", SamplerSettings(steps=10, seed=1))
m = get_generator().generate(request)[0]
np.savez(sys.argv[1], positions=m.positions, rotations=m.rotations, root_translation=m.root_translation,
         contacts=m.contacts, offsets=m.offsets)
"""


@pytest.fixture(scope="module")
def generated_walk(tmp_path_factory) -> PersonMotion:
    """2.5 s of "a person walks forward" from the default model, 10 steps, product defaults."""
    if not WEIGHTS.is_file():
        pytest.fail(f"the embedded default checkpoint {WEIGHTS} is missing")
    out = tmp_path_factory.mktemp("walk") / "walk.npz"
    done = subprocess.run(
        [sys.executable, "-c", GENERATE, str(out)], cwd=REPO, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr[-2000:]
    data = np.load(out)
    return PersonMotion("a person walks forward", *(data[k] for k in ("positions", "rotations")),
                        data["root_translation"], data["contacts"], data["offsets"])  # fmt: skip


def foot_tracks(obj, bone_map, frames: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Per frame and foot: the lowest world height of the ankle bone and every bone below it
    [F, 2], the ankle's world position [F, 2, 3]; and the rig's rest clearance: how high its lowest
    rest foot point stands above its origin where it stands on it (a skinned rig's toe joints sit
    a little above its soles), else 0."""
    world = np.array(obj.matrix_world)
    feet = []
    for side in ("left", "right"):
        bone = obj.data.bones[bone_map.bones[f"{side}_ankle"]]
        feet.append([bone.name] + [b.name for b in bone.children_recursive])

    def to_world(points):
        return np.asarray(points) @ world[:3, :3].T + world[:3, 3]

    rest = [to_world([p for n in names for p in (obj.data.bones[n].head_local, obj.data.bones[n].tail_local)])
            for names in feet]  # fmt: skip
    above = min(r[:, 2].min() for r in rest) - world[2, 3]
    clearance = above if 0.0 <= above <= 0.05 else 0.0
    lowest, ankles = np.zeros((frames, 2)), np.zeros((frames, 2, 3))
    for f in range(frames):
        bpy.context.scene.frame_set(1 + f)
        for k, names in enumerate(feet):
            pose = obj.pose.bones
            lowest[f, k] = to_world([p for n in names for p in (pose[n].head, pose[n].tail)])[:, 2].min()
            ankles[f, k] = to_world([pose[names[0]].head])[0]
    return lowest, ankles, clearance


def measure(obj, motion) -> dict[str, float]:
    """Floor gaps (median per foot over its contact frames, minus the rest clearance; the larger
    in size, and the mean of both: where the rig lands), and, inside the planted spans, the
    largest one-frame ankle move (3D) and the median horizontal ankle speed."""
    bone_map = bone_maps.detect_bone_map(obj)
    keyframes.write_action(obj, retarget.solve(obj, motion, bone_map), "Walk", 1, 30)
    frames = motion.positions.shape[0]
    lowest, ankles, clearance = foot_tracks(obj, bone_map, frames)
    floor = float(np.array(obj.matrix_world)[2, 3])
    gaps, steps, slides = [], [], []
    for k, channel in enumerate(retarget.ANKLE_CONTACT_CHANNELS):
        down = motion.contacts[:frames, channel] > retarget.CONTACT_THRESHOLD
        gaps.append(float(np.median(lowest[down, k])) - floor - clearance)
        move = np.diff(ankles[:, k], axis=0)
        for first, last in retarget.contact_spans(down):
            steps.extend(np.linalg.norm(move[first:last], axis=-1))
            slides.extend(np.linalg.norm(move[first:last, :2], axis=-1))
    return {
        "floor_gap_cm": 100 * max(gaps, key=abs),
        "landing_cm": 100 * float(np.mean(gaps)),
        "largest_planted_step_cm": 100 * float(np.max(steps)),
        "median_slide_cm_s": 100 * 30 * float(np.median(slides)),
        "planted_frames": float(len(steps)),
    }


@pytest.mark.parametrize("kind", ["own", "rigify", "mixamo", "bandai", "cmu"])
def test_keyed_rigs_stand_on_the_floor_and_hold_planted_feet(empty_scene, generated_walk, tmp_path, kind):
    obj = make_rig(kind, tmp_path, generated_walk.offsets)
    got = measure(obj, generated_walk)
    print(f"\n{kind}: " + ", ".join(f"{k} {v:.2f}" for k, v in got.items()))
    assert got["planted_frames"] >= 20  # a walk of 2.5 s plants each foot a few times
    assert abs(got["floor_gap_cm"]) <= 2.0, got
    assert abs(got["landing_cm"]) <= 1.0, got
    assert got["largest_planted_step_cm"] <= 5.0, got
    assert got["median_slide_cm_s"] <= 2.0, got


def test_a_raised_rig_stands_on_its_own_height(empty_scene, generated_walk, tmp_path):
    """The floor is where the rig stands: a Mixamo-style rig put on a 0.8 m platform walks on it."""
    obj = make_rig("mixamo", tmp_path, generated_walk.offsets)
    obj.location.z = 0.8
    bpy.context.view_layer.update()
    got = measure(obj, generated_walk)
    assert abs(got["landing_cm"]) <= 1.0, got
