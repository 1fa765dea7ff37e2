"""The command line: real output on shared recordings, one-line errors on bad input."""

import json
import subprocess
import sys

import pytest

from service.cli import main


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "service.cli", *args], capture_output=True, text=True, timeout=120)


def test_inspect_reports_what_a_user_needs(data_root, capsys):
    assert main(["inspect", str(data_root / "h36m/S5/walking_1.txt.xz"), "--format", "h36m"]) == 0
    out = capsys.readouterr().out
    assert "50 Hz, 3000 frames, 60.00 s" in out
    assert "13 of 13 mapped" in out
    for preset in ("paper", "full", "sparse8", "legs4"):
        assert f"  {preset}" in out
    assert "right knee flexion: -0.2 to 69.7 deg" in out


def test_inspect_json_and_corrected_rate(data_root, capsys):
    assert main(["inspect", str(data_root / "cmu_bvh/16_01.bvh.gz"), "--format", "bvh", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["rig"] == "cmu_asf_bvh"
    assert summary["rate_hz"] == 120.0 and abs(summary["declared_rate_hz"] - 30.0) < 0.01
    assert summary["segments_missing"] == []


def test_inspect_user_rig_reports_missing_segments(data_root, tmp_path, capsys):
    mapping = tmp_path / "legs.toml"
    mapping.write_text(
        'name = "legs only"\nunit_m = 0.01\n[segments]\n'
        'pelvis = { joint = "hip" }\nl_thigh = { joint = "lThigh" }\nr_thigh = { joint = "rThigh" }\n'
        'l_shank = { joint = "lShin" }\nr_shank = { joint = "rShin" }\n'
    )
    args = ["inspect", str(data_root / "cmu_bvh/07_01.bvh.gz"), "--format", "bvh", "--rig", str(mapping)]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "5 of 13 mapped; missing sternum" in out
    assert "legs4    ok" in out and "full     unusable" in out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["inspect", "missing.bvh", "--format", "bvh"], "missing.bvh: no such file"),
        (["inspect", "x.bvh", "--format", "fbx"], "invalid choice: 'fbx'"),
        (["inspect", "x.bvh"], "the following arguments are required: --format"),
        (["flap"], "invalid choice: 'flap'"),
        (["train", "--temporal-span", "8", "--data", "."], "a span of 8 frames over 4 layers sees past the window"),
        (["train", "--sequence-frames", "32", "--data", "."], "training on sequences needs a span model"),
        (["train", "--drop-path", "1", "--data", "."], "--drop-path is a probability, at least 0 and below 1"),
        (["train", "--flexion-balance", "2", "--data", "."], "--flexion-balance is a power between 0 and 1"),
        (["train", "--embed-dim", "33", "--data", "."], "--embed-dim is a width divisible by the 2 heads"),
        (["train", "--perturb-scale", "0", "--data", "."], "--perturb-scale is a positive factor"),
        (["train", "--budget-minutes", "-1", "--data", "."], "--budget-minutes is a training time, at least 0"),
    ],
)
def test_bad_flags_and_files_fail_in_one_line(args, message):
    result = _run(*args)
    assert result.returncode == 2
    assert message in result.stderr
    assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_malformed_and_wrong_format_files_fail_in_one_line(tmp_path, data_root):
    bad = tmp_path / "bad_1.txt"
    bad.write_text("1,2,3\n")
    for args, message in (
        ([str(bad), "--format", "h36m"], "bad_1.txt:1: expected 99 comma-separated values, found 3"),
        ([str(data_root / "h36m/S5/walking_1.txt.xz"), "--format", "bvh"], "not a BVH file"),
        ([str(data_root / "cmu_bvh/07_01.bvh.gz"), "--format", "bvh", "--rig", "bandai1"], "names joints"),
        ([str(data_root / "cmu_bvh/07_01.bvh.gz"), "--format", "bvh", "--rig", str(bad)], "not valid TOML"),
    ):
        result = _run("inspect", *args)
        assert result.returncode == 2, result.stderr
        assert message in result.stderr
        assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1
