"""Shared fixtures: the shared data folder (tests that need it skip, with the reason, without it)."""

from pathlib import Path

import pytest

DATA_ROOT = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture(scope="session")
def data_root() -> Path:
    if not DATA_ROOT.is_dir():
        pytest.skip(f"shared data folder not found at {DATA_ROOT}")
    return DATA_ROOT
