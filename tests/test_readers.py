import gzip
import lzma
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imu_pose.bvh_reader import read_bvh
from imu_pose.errors import MotionFileError
from imu_pose.expmap_reader import read_cmu_expmap, read_h36m

TWO_JOINT_BVH = """HIERARCHY
ROOT hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT knee
  {
    OFFSET 0 -40 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 -45 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0083333
1 90 2 0 0 0 0 0 0
1 90 2 90 0 0 0 30 0
"""


def _write(path: Path, text: str, compression: str) -> Path:
    data = text.encode()
    if compression == "gz":
        path = path.with_name(path.name + ".gz")
        path.write_bytes(gzip.compress(data))
    elif compression == "xz":
        path = path.with_name(path.name + ".xz")
        path.write_bytes(lzma.compress(data))
    else:
        path.write_text(text)
    return path


@pytest.mark.parametrize("compression", ["plain", "gz", "xz"])
def test_bvh_hierarchy_channels_and_compression(tmp_path, compression):
    motion = read_bvh(_write(tmp_path / "two.bvh", TWO_JOINT_BVH, compression))
    assert motion.skeleton.names == ("hips", "knee", "knee_end")
    assert motion.rate_hz == 120.0 and motion.n_frames == 2
    np.testing.assert_allclose(motion.root_position_m, [[1, 90, 2], [1, 90, 2]])
    # Frame 1: hips Z 90 deg, knee X 30 deg, intrinsic Z-X-Y.
    hips = Rotation.from_quat(motion.local_quats[1, 0])
    assert (hips * Rotation.from_euler("z", 90, degrees=True).inv()).magnitude() < 1e-9
    pose = motion.global_pose()
    # End site: hips turn then knee bend of the 45-unit shank.
    end = np.array([1, 90, 2]) + Rotation.from_euler("z", 90, degrees=True).apply([0, -40, 0])
    end = end + (hips * Rotation.from_euler("x", 30, degrees=True)).apply([0, -45, 0])
    np.testing.assert_allclose(pose.positions_m[1, 2], end, atol=1e-9)


def test_bvh_truncated_names_file_and_line(tmp_path):
    path = _write(tmp_path / "cut.bvh", TWO_JOINT_BVH.rsplit("\n", 2)[0] + "\n", "plain")
    with pytest.raises(MotionFileError, match=r"cut\.bvh:19: truncated: 2 frames declared, 1 found"):
        read_bvh(path)


def test_bvh_bad_number_names_line(tmp_path):
    path = _write(tmp_path / "bad.bvh", TWO_JOINT_BVH.replace("1 90 2 90", "1 90 x 90"), "plain")
    with pytest.raises(MotionFileError, match=r"bad\.bvh:20: frame 1: not a number"):
        read_bvh(path)


def test_bvh_wrong_channel_count_names_line(tmp_path):
    path = _write(tmp_path / "short.bvh", TWO_JOINT_BVH.replace("1 90 2 0 0 0 0 0 0", "1 90 2 0 0 0 0 0"), "plain")
    with pytest.raises(MotionFileError, match=r"short\.bvh:19: frame 0: expected 9 numbers, found 8"):
        read_bvh(path)


def test_bvh_broken_hierarchy(tmp_path):
    path = _write(tmp_path / "h.bvh", TWO_JOINT_BVH.replace("  OFFSET 0 -40 0\n", "  OFFSET 0 -40\n"), "plain")
    with pytest.raises(MotionFileError, match=r"h\.bvh:8: OFFSET: expected 3 numbers"):
        read_bvh(path)
    path = _write(tmp_path / "n.bvh", "hello\n", "plain")
    with pytest.raises(MotionFileError, match="not a BVH file"):
        read_bvh(path)


def _h36m_text(n_frames: int, knee_x: float) -> str:
    rows = []
    for frame in range(n_frames):
        values = np.zeros((33, 3))
        values[0] = [0.0, 0.0, 10.0]  # 10 mm forward per frame, in the body frame
        values[1] = [0.0, 0.1, 0.0]  # turn 0.1 rad per frame about the vertical
        values[3, 0] = knee_x * (frame + 1)  # the right knee (row 2 + joint 1)
        rows.append(",".join(f"{v:.7f}" for v in values.ravel()))
    return "\n".join(rows) + "\n"


@pytest.mark.parametrize("compression", ["plain", "gz", "xz"])
def test_h36m_integrates_root_changes(tmp_path, compression):
    motion = read_h36m(_write(tmp_path / "walk_1.txt", _h36m_text(3, -0.2), compression))
    assert motion.rate_hz == 50.0 and motion.n_frames == 3
    # Root rotation accumulates: after frame t it is R(-0.1 (t + 1)) about y (file convention flipped).
    for frame in range(3):
        expected = Rotation.from_rotvec([0, -0.1 * (frame + 1), 0])
        got = Rotation.from_quat(motion.local_quats[frame, 0])
        assert (got * expected.inv()).magnitude() < 1e-9
    # Translation: each 10 mm step is taken in the body frame of the frame before.
    position = np.zeros(3)
    for frame in range(3):
        position = position + Rotation.from_rotvec([0, -0.1 * frame, 0]).apply([0, 0, 0.01])
        np.testing.assert_allclose(motion.root_position_m[frame], position, atol=1e-12)


def test_h36m_malformed_line_is_named(tmp_path):
    lines = _h36m_text(4, -0.2).splitlines()
    lines[2] = lines[2].rsplit(",", 1)[0]
    path = _write(tmp_path / "bad_1.txt", "\n".join(lines), "xz")
    with pytest.raises(MotionFileError, match=r"bad_1\.txt\.xz:3: expected 99 comma-separated values, found 98"):
        read_h36m(path)
    lines = _h36m_text(4, -0.2).splitlines()
    lines[1] = lines[1].replace("10.0000000", "nan", 1)
    path = _write(tmp_path / "nan_1.txt", "\n".join(lines), "plain")
    with pytest.raises(MotionFileError, match=r"nan_1\.txt:2: value is NaN or infinite"):
        read_h36m(path)


def test_corrupt_compressed_file(tmp_path):
    path = tmp_path / "broken.txt.xz"
    path.write_bytes(lzma.compress(b"1,2,3\n" * 100)[:40])
    with pytest.raises(MotionFileError, match="cannot decompress"):
        read_h36m(path)


def test_cmu_expmap_wrong_width(tmp_path):
    path = _write(tmp_path / "w.txt", _h36m_text(2, 0.0), "plain")  # 99 values, CMU needs 117
    with pytest.raises(MotionFileError, match=r"w\.txt:1: expected 117"):
        read_cmu_expmap(path)


def test_empty_file(tmp_path):
    path = _write(tmp_path / "e.txt", "\n\n", "plain")
    with pytest.raises(MotionFileError, match="no frames"):
        read_h36m(path)
