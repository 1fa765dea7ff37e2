"""The ASF/AMC reader on small files the tests write, and on the shared CMU and HDM05 data."""

import re
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imu_pose.amc_reader import INCH_M, find_asf, read_amc, read_asf
from imu_pose.errors import MotionFileError
from imu_pose.recording import load_recording
from service.cli import build_parser, main
from tests.test_readers import _write  # plain, gzip or xz

# Two-bone leg: 1/0.5 inch per length unit, the femur's frame turned 20 deg about z.
ASF = """# a comment
:version 1.10
:name test
:units
  mass 1.0
  length 0.5
  angle deg
:documentation
   free text: with words
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name femur
     direction 0 -1 0
     length 10
     axis 0 0 20 XYZ
    dof rx ry rz
    limits (-160.0 20.0)
           (-70.0 70.0)
           (-60.0 70.0)
  end
  begin
     id 2
     name tibia
     direction 0 -1 0
     length 9
     axis 0 0 0 XYZ
    dof rz rx
  end
  begin
     id 3
     name hipjoint
     direction 1 0 0
     length 2
     axis 0 0 0 XYZ
  end
:hierarchy
  begin
    root femur hipjoint
    femur tibia
  end
"""

AMC = """#!OML:ASF test.asf
:FULLY-SPECIFIED
:DEGREES
1
root 1 40 2 0 0 0
femur 0 0 0
tibia 0 0
2
root 1 40 2 0 90 0
femur 10 0 0
tibia 5 30
"""


def _pair(tmp_path: Path, asf: str = ASF, amc: str = AMC, compression: str = "plain") -> Path:
    _write(tmp_path / "leg.asf", asf, compression)
    return _write(tmp_path / "leg_01.amc", amc, compression)


@pytest.mark.parametrize("compression", ["plain", "gz", "xz"])
def test_skeleton_units_and_dof_order(tmp_path, compression):
    motion = read_amc(_pair(tmp_path, compression=compression))
    unit_m = INCH_M / 0.5
    assert motion.format == "amc" and motion.rate_hz == 120.0 and motion.n_frames == 2
    assert motion.skeleton.names == ("root", "femur", "tibia", "tibia_end", "hipjoint", "hipjoint_end")
    np.testing.assert_allclose(motion.skeleton.offsets_m[2], [0, -10 * unit_m, 0])  # tibia at the femur's end
    np.testing.assert_allclose(motion.skeleton.offsets_m[3], [0, -9 * unit_m, 0])
    np.testing.assert_allclose(motion.root_position_m, [[unit_m, 40 * unit_m, 2 * unit_m]] * 2)
    # Frame 2: root 90 deg about y; femur 10 deg about its own x (the axis turned 20 deg about z);
    # tibia "dof rz rx" with values 5 30: rz first, then rx.
    local = Rotation.from_quat(motion.local_quats[1])
    assert (local[0] * Rotation.from_euler("y", 90, degrees=True).inv()).magnitude() < 1e-9
    axis = Rotation.from_euler("z", 20, degrees=True)
    femur = axis * Rotation.from_euler("x", 10, degrees=True) * axis.inv()
    assert (local[1] * femur.inv()).magnitude() < 1e-9
    tibia = Rotation.from_euler("x", 30, degrees=True) * Rotation.from_euler("z", 5, degrees=True)
    assert (local[2] * tibia.inv()).magnitude() < 1e-9
    # At frame 1 every value is zero: the rest pose, every joint frame aligned with the world.
    assert np.allclose(motion.global_pose().orientations[0], [0, 0, 0, 1])


def test_radians_and_another_root_order(tmp_path):
    asf = ASF.replace("angle deg", "angle rad").replace("order TX TY TZ RX RY RZ", "order RY TX TY TZ RX RZ")
    amc = AMC.replace(":DEGREES\n", "").replace("root 1 40 2 0 90 0", "root 1.5 1 40 2 0 0")
    motion = read_amc(_pair(tmp_path, asf, amc))
    root = Rotation.from_quat(motion.local_quats[1, 0])
    assert (root * Rotation.from_euler("y", 1.5).inv()).magnitude() < 1e-9
    np.testing.assert_allclose(motion.root_position_m[1], np.array([1, 40, 2]) * INCH_M / 0.5)


def test_asf_found_beside_or_named(tmp_path):
    folder = tmp_path / "07"
    folder.mkdir()
    _write(folder / "07.asf", ASF, "xz")
    _write(folder / "other.asf", ASF.replace("length 10", "length 20"), "plain")
    amc = _write(folder / "07_01.amc", AMC, "plain")
    assert find_asf(amc).name == "07.asf.xz"  # the one whose name begins the AMC's
    named = read_amc(amc, folder / "other.asf")
    assert named.skeleton.offsets_m[2, 1] == pytest.approx(-20 * INCH_M / 0.5)
    lonely = tmp_path / "lonely"
    lonely.mkdir()
    with pytest.raises(MotionFileError, match="no skeleton: name its ASF file"):
        read_amc(_write(lonely / "x.amc", AMC, "plain"))


AMC_ERRORS = [
    (AMC.replace("tibia 5 30", "knee 5 30"), 11, "bone 'knee' is not in the ASF"),
    (AMC.replace("femur 10 0 0", "femur 10 0"), 10, "femur: expected 3 numbers, found 2"),
    (AMC.replace("\n2\n", "\n3\n"), 8, "frame number 3 out of order (after frame 1)"),
    (AMC.replace("tibia 5 30", "tibia 5 x30"), 11, "not a number"),
    (AMC.replace("tibia 5 30\n", ""), 8, "frame 2 lacks tibia"),  # truncated: the last frame ends early
    (AMC.replace("femur 10 0 0", "hipjoint 1"), 10, "bone 'hipjoint' has no degrees of freedom"),
    (AMC.replace("tibia 0 0\n", "tibia 0 0\ntibia 0 0\n"), 8, "bone 'tibia' twice in frame 1"),
    ("#!OML\n:FULLY-SPECIFIED\n", 2, "no frames"),
]


@pytest.mark.parametrize(("amc", "line", "message"), AMC_ERRORS)
def test_malformed_amc_names_file_and_line(tmp_path, amc, line, message):
    path = _pair(tmp_path, amc=amc)
    with pytest.raises(MotionFileError, match=re.escape(message)) as caught:
        read_amc(path)
    assert caught.value.path == str(path) and caught.value.line == line


ASF_ERRORS = [
    (ASF.replace("    femur tibia\n", "    femur shin\n"), 45, "hierarchy names a bone the ASF lacks: 'shin'"),
    (ASF.replace("length 9", "length nine"), 31, "length: not a number"),
    (ASF.replace("dof rz rx", "dof rz rw"), 33, "dof must list rx, ry, rz"),
    (ASF.replace("angle deg", "angle grad"), 7, "angle unit must be deg or rad"),
    (ASF.replace("axis 0 0 20 XYZ", "axis 0 0 20 XYY"), 21, "axis order must be X, Y and Z"),
    (ASF.replace("    femur tibia\n", ""), 29, "bone 'tibia' is not in the hierarchy"),
    (ASF.split(":hierarchy")[0], 41, "no ':hierarchy' section"),
    (ASF.split("  end\n  begin\n     id 3")[0], 29, "bone 'tibia' has no 'end'"),  # truncated in a bone
    (ASF.replace("order TX TY TZ RX RY RZ", "order TX TY TQ"), 11, "root order must list"),
]


@pytest.mark.parametrize(("asf", "line", "message"), ASF_ERRORS)
def test_malformed_asf_names_file_and_line(tmp_path, asf, line, message):
    _pair(tmp_path, asf=asf)
    with pytest.raises(MotionFileError, match=re.escape(message)) as caught:
        read_asf(tmp_path / "leg.asf")
    assert caught.value.path == str(tmp_path / "leg.asf") and caught.value.line == line


def test_the_command_line_fails_in_one_line_with_exit_code_2(tmp_path, capsys):
    path = _pair(tmp_path, amc=AMC.replace("femur 10 0 0", "femur 10 0"))
    assert main(["inspect", str(path), "--format", "amc", "--rig", "cmu_asf"]) == 2
    err = capsys.readouterr().err
    assert err == f"kneestream: error: {path}:10: femur: expected 3 numbers, found 2\n"


def test_rig_help_lists_every_built_in_rig_and_missing_joints_show_the_nearest(tmp_path, data_root):
    from imu_pose.rig import BUILTIN_RIGS

    inspect = build_parser()._subparsers._group_actions[0].choices["inspect"]
    help_text = " ".join(inspect.format_help().split())
    assert all(name in help_text for name in BUILTIN_RIGS)
    mapping = tmp_path / "typo.toml"
    mapping.write_text('name = "typo"\nunit_m = 0.01\n[segments]\nr_thigh = { joint = "rThig" }\n')
    with pytest.raises(MotionFileError, match=r"rThig \(nearest in the file: rThigh"):
        load_recording(data_root / "cmu_bvh/07_01.bvh.gz", "bvh", mapping)


@pytest.mark.parametrize("folder", ["cmu_amc/02", "hdm05/bd"])
def test_shared_data_amc_reads_upright_in_metres(data_root, folder):
    from imu_pose.canonical import segment_orientations
    from imu_pose.datasets import describe
    from imu_pose.presets import knee_flexion_deg

    file = describe(sorted((data_root / folder).glob("*.amc.xz"))[0])
    recording = load_recording(file.path, file.format, file.rig, rate_hz=file.rate_hz)
    assert recording.rig.name == {"cmu_amc": "cmu_asf", "hdm05": "hdm05"}[file.dataset]
    # hips a little under a metre above the floor: the :units length divisor and inches are right
    assert 0.7 < np.median(recording.motion.root_position_m[:, 1]) < 1.1
    orientations = segment_orientations(recording.motion, recording.rig)
    assert len(orientations.segments) == 13
    flexion = knee_flexion_deg(orientations)
    assert flexion.max() - flexion.min() > 30 and flexion.max() < 175
    if file.dataset == "cmu_amc":  # a walk straightens the knee
        assert -10 < flexion.min() < 20


def test_inspect_reads_an_amc_with_the_asf_beside_it(data_root, capsys):
    assert main(["inspect", str(data_root / "cmu_amc/02/02_01.amc.xz"), "--format", "amc"]) == 0
    out = capsys.readouterr().out
    assert "format:    amc (rig cmu_asf)" in out and "343 frames" in out


# The right leg as CMU's and HDM05's ASFs lay it out (the Vicon model: femur and tibia along the
# same splayed direction, both frames turned -20 deg about z, the tibia's one dof rx about an axis
# square to the bone), so that a knee value in an AMC is the knee angle itself.
VICON_LEG_ASF = ASF.replace("direction 0 -1 0\n     length 10\n     axis 0 0 20 XYZ",
                            "direction -0.34202 -0.939693 0\n     length 10\n     axis 0 0 -20 XYZ")\
    .replace("direction 0 -1 0\n     length 9\n     axis 0 0 0 XYZ\n    dof rz rx",
             "direction -0.34202 -0.939693 0\n     length 9\n     axis 0 0 -20 XYZ\n    dof rx")  # fmt: skip


def _knee_angles(motion) -> np.ndarray:
    positions = motion.global_pose().positions_m
    thigh = positions[:, 2] - positions[:, 1]
    shank = positions[:, 3] - positions[:, 2]
    cosine = np.sum(thigh * shank, axis=1) / np.linalg.norm(thigh, axis=1) / np.linalg.norm(shank, axis=1)
    return np.degrees(np.arccos(np.clip(cosine, -1, 1)))


def test_a_vicon_knee_value_is_the_knee_angle_and_a_twisted_femur_reads_past_180(tmp_path):
    """The reader adds no knee offset: the bones' angle is the AMC's tibia value. HDM05's standing
    knees read 20-35 deg because its files say so; a deep squat past 180 deg (HDM05 dg) is the femur
    turned 180 deg about its own long axis (femur ry 180), the same bone positions as 360 minus it."""
    frames = [(0, 0), (0, 30), (0, 156), (180, 204)]
    amc = "#!OML\n:FULLY-SPECIFIED\n:DEGREES\n" + "".join(
        f"{n}\nroot 0 40 0 0 0 0\nfemur 0 {twist} 0\ntibia {knee}\n" for n, (twist, knee) in enumerate(frames, 1)
    )
    motion = read_amc(_pair(tmp_path, VICON_LEG_ASF, amc))
    np.testing.assert_allclose(_knee_angles(motion), [0, 30, 156, 156], atol=1e-6)
    positions = motion.global_pose().positions_m
    np.testing.assert_allclose(positions[3], positions[2], atol=1e-5)  # twisted: same leg, shank turned


def test_hdm05_knee_offset_is_in_its_files(data_root):
    """Evidence for docs/data.md: HDM05's ASFs are CMU's model line for line (units, root, every
    bone's axis, dof and limits; only calibrated directions and lengths differ), the reader's
    knee is the file's rtibia value, and the files' own values break the ASF's limits."""
    import lzma

    from imu_pose.canonical import segment_orientations
    from imu_pose.presets import knee_flexion_deg

    def layout(path: Path) -> list[list[str]]:
        """Every line but calibrated directions and lengths, numbers rounded to 0.01."""
        with lzma.open(path, "rt", encoding="latin1") as text:
            lines = [line.split("#")[0].replace("(", " ").replace(")", " ").split() for line in text]
        kept = [w for w in lines if w and w[0] not in ("direction", "length", "id", "name")]
        rounded = [[f"{round(float(x), 2) + 0.0:.2f}" if x[-1].isdigit() else x for x in w] for w in kept]
        return [w for w in rounded if w[0] != ":name"]

    def raw(path: Path, bone: str) -> np.ndarray:
        with lzma.open(path, "rt", encoding="latin1") as text:
            return np.array([float(w[1]) for w in (line.split() for line in text) if w and w[0] == bone])

    cmu = layout(data_root / "cmu_amc/02/02.asf.xz")
    for actor in ("bd", "bk", "dg", "mm", "tr"):
        hdm = layout(data_root / f"hdm05/{actor}/HDM_{actor}.asf.xz")
        assert hdm == cmu, actor
    # a throw starts and ends standing still: the file's knee never comes under 20 deg
    throw = data_root / "hdm05/bd/HDM_bd_throwBasketball_001_120.amc.xz"
    recording = load_recording(throw, "amc", "hdm05")
    flexion = knee_flexion_deg(segment_orientations(recording.motion, recording.rig))
    np.testing.assert_allclose(flexion, raw(throw, "rtibia"), atol=1e-3)
    assert raw(throw, "rtibia").min() > 25
    # dg's deep squat: the file's knee reads 204 deg (over the ASF's limit of 170) while its femur
    # is turned 180 deg about itself
    squat = raw(data_root / "hdm05/dg/HDM_dg_squat1Reps_026_120.amc.xz", "rtibia")
    assert squat.max() > 200 and 19 < squat[0] < 20
