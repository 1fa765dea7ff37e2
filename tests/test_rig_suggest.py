"""`kneestream rig suggest`: from no mapping at all, a draft that gives the built-in rigs' segment
orientations on their own walks; turns where a zero pose is no natural posture."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imu_pose.bvh_reader import read_bvh
from imu_pose.canonical import segment_orientations
from imu_pose.datasets import discover
from imu_pose.recording import load_recording
from imu_pose.rig import load_rig
from imu_pose.rig_suggest import suggest_rig
from imu_pose.segments import SEGMENTS
from service.cli import main

WALKS = {
    "cmu_bvh": lambda f: f.category == "walk" and f.subject not in ("03", "06"),
    "bandai1": lambda f: f.category == "walk",
}


def _walks(data_root, rig):
    return [f.path for f in discover(data_root, rig) if WALKS[rig](f)]


def _angles_deg(path, built_in, draft):
    """Per segment, the largest angle over frames between the built-in mapping's orientation and the draft's."""
    recording = load_recording(path, "bvh", built_in)
    ours = segment_orientations(recording.motion, recording.rig)
    theirs = segment_orientations(recording.motion, draft)
    return {
        s: float(np.degrees((ours.rotation(s).inv() * theirs.rotation(s)).magnitude()).max()) for s in ours.segments
    }


@pytest.mark.parametrize("rig", ["cmu_bvh", "bandai1"])
def test_draft_from_no_mapping_matches_the_built_in_rig(data_root, tmp_path, rig, capsys):
    walks = _walks(data_root, rig)
    draft_path = tmp_path / f"{rig}_draft.toml"
    assert main(["rig", "suggest", *map(str, walks), "--out", str(draft_path)]) == 0
    draft = load_rig(draft_path)  # the documented format: it parses as any mapping does
    assert draft.unit_m == load_rig(rig).unit_m and draft.up == "+y"
    assert {s: m.joint for s, m in draft.segments.items()} == {s: m.joint for s, m in load_rig(rig).segments.items()}
    for walk in walks[::4]:  # the angle is the same in every frame of every walk: each joint's T-pose differs
        angles = _angles_deg(walk, rig, draft)
        assert set(angles) == set(SEGMENTS)
        assert max(angles.values()) < 5.0, (walk.name, angles)
    assert "check it with kneestream inspect" in capsys.readouterr().err


def _pitch_joint_frame(motion, joint, pitch):
    """The same movement with ``joint``'s own frame turned by ``pitch``: as a rig whose zero pose
    holds that segment in another posture (its children's offsets and rotations absorb the turn)."""
    skeleton = motion.skeleton
    index = skeleton.index(joint)
    quats = motion.local_quats.copy()
    translations = np.array(np.broadcast_to(motion.translations_m, motion.translations_m.shape))
    offsets = skeleton.offsets_m.copy()
    quats[:, index] = (Rotation.from_quat(quats[:, index]) * pitch).as_quat()
    for child in (c for c, p in enumerate(skeleton.parents) if p == index):
        quats[:, child] = (pitch.inv() * Rotation.from_quat(quats[:, child])).as_quat()
        offsets[child] = pitch.inv().apply(offsets[child])
        translations[:, child] = pitch.inv().apply(translations[:, child])
    return replace(
        motion, skeleton=replace(skeleton, offsets_m=offsets), local_quats=quats, translations_m=translations
    )


def test_a_head_pitched_in_the_zero_pose_is_turned_back(data_root):
    pitch = Rotation.from_rotvec([26.0, 0.0, 0.0], degrees=True)  # its +Y tipped 26 deg towards forward
    walks = _walks(data_root, "cmu_bvh")
    motions = [_pitch_joint_frame(read_bvh(w).from_frame(8), "head", pitch) for w in walks]
    suggestion = suggest_rig(motions, "pitched")
    head = next(s for s in suggestion.segments if s.segment == "head")
    assert head.axes == ("+X", "+Y") and head.turn_deg is not None
    assert np.allclose(head.turn_deg, [26.0, 0.0, 0.0], atol=3.0), head.turn_deg
    assert all(s.turn_deg is None for s in suggestion.segments if s.segment != "head")
    # The draft on the pitched rig gives the head the built-in rig's orientation on the true one.
    truth = load_recording(walks[0], "bvh", "cmu_bvh")
    theirs = segment_orientations(truth.motion, truth.rig).rotation("head")
    ours = segment_orientations(motions[0], suggestion.as_rig()).rotation("head")  # the same frames
    assert np.degrees((theirs.inv() * ours).magnitude()).max() < 2.0


def test_a_draft_keeps_its_unit_and_joints(data_root, tmp_path, capsys):
    draft = tmp_path / "start.toml"
    draft.write_text('name = "mine"\nunit_m = 0.02\n[segments]\nr_thigh = "rButtock"\n')
    walk = data_root / "cmu_bvh/07_01.bvh.gz"
    assert main(["rig", "suggest", str(walk), "--rig", str(draft)]) == 0
    out = capsys.readouterr().out
    assert 'name = "mine"' in out and "unit_m = 0.02" in out
    assert 'r_thigh = { joint = "rButtock"' in out and 'l_thigh = { joint = "lThigh"' in out


def test_a_skeleton_without_legs_fails_in_one_line(tmp_path, capsys):
    bvh = tmp_path / "arm.bvh"
    bvh.write_text(
        "HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
        " JOINT b\n {\n  OFFSET 0 -10 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n"
        "  End Site\n  {\n   OFFSET 0 -10 0\n  }\n }\n}\n"
        "MOTION\nFrames: 2\nFrame Time: 0.01\n0 0 0 0 0 0 0 0 0\n1 0 0 0 0 0 5 0 0\n"
    )
    assert main(["rig", "suggest", str(bvh)]) == 2
    assert "found no two legs" in capsys.readouterr().err
