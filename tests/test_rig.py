import numpy as np
import pytest

from imu_pose.canonical import segment_orientations
from imu_pose.errors import MotionFileError
from imu_pose.presets import PRESETS, joint_tokens
from imu_pose.recording import load_recording
from imu_pose.rig import load_rig, parse_rig


def test_user_mapping_file_equals_the_built_in(data_root, tmp_path):
    """A user's mapping of the cgspeed rig, written from its documented format, gives the same angles."""
    names = {
        "pelvis": "hip", "sternum": "chest", "head": "head", "l_shoulder": "lCollar", "r_shoulder": "rCollar",
        "l_upper_arm": "lShldr", "r_upper_arm": "rShldr", "l_forearm": "lForeArm", "r_forearm": "rForeArm",
        "l_thigh": "lThigh", "r_thigh": "rThigh", "l_shank": "lShin", "r_shank": "rShin",
    }  # fmt: skip
    mapping = tmp_path / "mine.toml"
    mapping.write_text(
        'name = "mine"\nunit_m = 0.01\nup = "+y"\nlead_in_frames = 8\n[segments]\n'
        + "".join(f'{segment} = "{joint}"\n' for segment, joint in names.items())
    )
    path = data_root / "cmu_bvh/02_01.bvh.gz"
    mine = load_recording(path, "bvh", mapping)
    builtin = load_recording(path, "bvh", "cmu_bvh")
    for preset in PRESETS.values():
        np.testing.assert_allclose(
            joint_tokens(segment_orientations(mine.motion, mine.rig), preset),
            joint_tokens(segment_orientations(builtin.motion, builtin.rig), preset),
            atol=1e-12,
        )


def test_z_up_rig_is_turned_to_y_up():
    rig = parse_rig('up = "+z"\n[segments]\npelvis = "root"\n', "z-up")
    assert np.allclose(rig.world_to_canonical.apply([0, 0, 1]), [0, 1, 0])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[segments]\nknee = 'x'\n", "unknown segment 'knee'"),
        ("[segments]\npelvis = { joint = 'a', axes = ['+X', '+X'] }\n", "axes must be two perpendicular"),
        ("[segments]\npelvis = { joint = 'a', turn = [1, 2] }\n", "turn must be three numbers"),
        ("up = '-y'\n[segments]\npelvis = 'a'\n", "up must be one of"),
        ("unit_m = -1\n[segments]\npelvis = 'a'\n", "unit_m must be a positive"),
        ("name = 'x'\n", "needs a [segments] table"),
        ("[segments\n", "not valid TOML"),
    ],
)
def test_bad_mappings_name_the_problem(text, message):
    with pytest.raises(MotionFileError, match=message.replace("[", r"\[")):
        parse_rig(text, "bad.toml")


def test_builtin_rigs_load():
    for name in ("h36m", "cmu_expmap", "cmu_bvh", "cmu_asf_bvh", "bandai1"):
        assert load_rig(name).name == name
