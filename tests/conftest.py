"""Shared fixtures: the shared data folder (tests that need it skip, with the reason, without it).

The folder is the one the commands use: ``$KNEESTREAM_DATA``, else ``../shared/data`` beside the
repository (``imu_pose.datasets.default_data_root``), so that a checkout anywhere runs the data
tests with the variable set.
"""

from pathlib import Path

import pytest

from imu_pose.datasets import NO_SHARED_DATA, default_data_root


@pytest.fixture(scope="session")
def data_root() -> Path:
    root = default_data_root()
    if root is None:
        pytest.skip(NO_SHARED_DATA)
    return root
