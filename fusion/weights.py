"""Where the shipped fusion artefacts live: the thigh estimator and each preset's variance calibration."""

from pathlib import Path

from fusion.variance import SourceCalibrations, load_calibrations

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"


def default_thigh_weights() -> Path:
    return WEIGHTS_DIR / "thigh.pt"


def default_calibrations(preset: str) -> Path:
    """Fitted for the shipped AEPM model of ``preset`` with the shipped thigh estimator."""
    return WEIGHTS_DIR / f"variance-{preset}.json"


def calibrations_for(preset: str, path: Path | None = None) -> tuple[Path | None, SourceCalibrations | None]:
    """The variance calibration at ``path`` (which must exist), else the shipped one of ``preset``
    where there is one; (None, None) when there is none: each source keeps its own variance."""
    if path is not None:
        if not Path(path).is_file():
            raise ValueError(f"{path}: no such variance calibration file")
        return Path(path), load_calibrations(path)
    shipped = default_calibrations(preset)
    return (shipped, load_calibrations(shipped)) if shipped.is_file() else (None, None)
