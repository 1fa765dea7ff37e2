"""Every file of the shared data that the readers claim to support loads, with sane contents."""

import numpy as np
import pytest

from imu_pose.canonical import segment_orientations
from imu_pose.datasets import DATASETS, discover
from imu_pose.presets import PRESETS, joint_tokens, knee_flexion_deg
from imu_pose.recording import load_recording


# HDM05's AMC files carry knee values of 20-35 deg at standing and past 180 in deep squats (issue 24):
# the offset is in the files (docs/data.md, tests/test_amc_reader.py::test_hdm05_knee_offset_is_in_its_files).
@pytest.mark.parametrize(
    "dataset",
    [pytest.param(d, marks=pytest.mark.xfail(reason="HDM05 knee offset", strict=True)) if d == "hdm05" else d
     for d in DATASETS],
)  # fmt: skip
def test_every_file_loads(data_root, dataset):
    files = discover(data_root, dataset)
    assert files, f"no {dataset} files found"
    for file in files:
        recording = load_recording(file.path, file.format, file.rig, rate_hz=file.rate_hz)
        motion = recording.motion
        assert motion.n_frames > 10 and motion.rate_hz in (30.0, 50.0, 120.0), file.path
        orientations = segment_orientations(motion, recording.rig)
        tokens = joint_tokens(orientations, PRESETS["full"])
        assert np.all(np.isfinite(tokens)), file.path
        flexion = knee_flexion_deg(orientations)
        assert flexion.min() > -30 and flexion.max() < 175, file.path
