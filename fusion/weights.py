"""Where the shipped fusion artefacts live: the thigh estimator and each preset's variance calibration."""

from pathlib import Path

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"


def default_thigh_weights() -> Path:
    return WEIGHTS_DIR / "thigh.pt"


def default_calibrations(preset: str) -> Path:
    """Fitted for the shipped AEPM model of ``preset`` with the shipped thigh estimator."""
    return WEIGHTS_DIR / f"variance-{preset}.json"
