"""`kneestream inspect` shows the posture of upright frames and warns where no body stands so."""

import gzip
import json
import re
from importlib import resources

from service.cli import main

WALK = "cmu_bvh/07_01.bvh.gz"


def _wrong_thigh_rig(tmp_path):
    """The built-in cmu_bvh mapping with the right thigh's axes turned 90 deg about the forward axis."""
    text = resources.files("imu_pose").joinpath("rigs/cmu_bvh.toml").read_text()
    wrong = text.replace('r_thigh = { joint = "rThigh" }', 'r_thigh = { joint = "rThigh", axes = ["+Y", "-X"] }')
    assert wrong != text
    path = tmp_path / "wrong_thigh.toml"
    path.write_text(wrong)
    return path


def test_a_thigh_pointing_sideways_is_warned_of_and_fails(data_root, tmp_path, capsys):
    rig = _wrong_thigh_rig(tmp_path)
    assert main(["inspect", str(data_root / WALK), "--format", "bvh", "--rig", str(rig)]) == 1
    out = capsys.readouterr().out
    assert "13 of 13 mapped" in out  # every segment is mapped, and yet:
    assert re.search(r"warning: r_thigh points sideways \(out\), 8\d deg out of the body's forward plane", out)
    assert "warning: right knee flexion stays within 89" in out and "it never straightens" in out
    assert "warning: right knee bends" in out


def test_warnings_are_in_the_json_too(data_root, tmp_path, capsys):
    rig = _wrong_thigh_rig(tmp_path)
    assert main(["inspect", str(data_root / WALK), "--format", "bvh", "--rig", str(rig), "--json"]) == 1
    summary = json.loads(capsys.readouterr().out)
    assert any(w.startswith("r_thigh points sideways") for w in summary["posture"]["warnings"])
    pointing = {p["segment"]: p for p in summary["posture"]["pointing"]}
    assert pointing["r_thigh"]["points"] == "out" and pointing["l_thigh"]["points"] == "down"


def test_built_in_walks_stand_as_people_do(data_root, capsys):
    for path, fmt in ((WALK, "bvh"), ("bandai1/dataset-1_walk_normal_001.bvh.gz", "bvh"),
                      ("h36m/S5/walking_1.txt.xz", "h36m")):  # fmt: skip
        assert main(["inspect", str(data_root / path), "--format", fmt]) == 0, path
        out = capsys.readouterr().out
        assert "warning" not in out
        lines = dict(re.findall(r"^  (\w+) +points (\w+)", out, re.MULTILINE))
        assert lines["pelvis"] == lines["sternum"] == lines["head"] == "up", path
        assert {lines[s] for s in ("l_thigh", "r_thigh", "l_shank", "r_shank")} == {"down"}, path
        assert lines["l_shoulder"] == lines["r_shoulder"] == "out", path
        assert {lines[s] for s in ("l_upper_arm", "r_upper_arm")} <= {"down", "out"}, path


def test_joints_are_counted_without_end_sites(data_root, capsys):
    path = data_root / WALK
    with gzip.open(path, "rt") as file:
        text = file.read()
    n_joints = len(re.findall(r"^\s*(?:ROOT|JOINT) ", text, re.MULTILINE))
    n_end_sites = len(re.findall(r"^\s*End Site", text, re.MULTILINE))
    assert main(["inspect", str(path), "--format", "bvh"]) == 0
    assert f"skeleton:  {n_joints} joints and {n_end_sites} end sites" in capsys.readouterr().out
