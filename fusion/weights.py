"""Where the shipped fusion artefacts live: the thigh estimator, and the variance calibrations
of the shipped AEPM models (each names the weights it was fitted for)."""

import json
from pathlib import Path

from aepm.weights import sha256
from fusion.variance import SourceCalibrations, load_calibrations

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"


def default_thigh_weights() -> Path:
    return WEIGHTS_DIR / "thigh.pt"


def default_calibrations(preset: str) -> Path:
    """Fitted for the shipped AEPM model of ``preset`` with the shipped thigh estimator."""
    return WEIGHTS_DIR / f"variance-{preset}.json"


def calibrations_for(
    aepm_weights: Path, thigh_weights: Path, path: Path | None = None
) -> tuple[Path | None, SourceCalibrations | None]:
    """The variance calibration fitted for this AEPM and thigh estimator: the file at ``path``
    (which must exist and name these weights), else the shipped one that names them; (None, None)
    when there is none, and each source keeps its own variance. A calibration says how far one
    model's spread is to be trusted: applied to another model it means nothing."""
    wanted = (sha256(aepm_weights), sha256(thigh_weights))
    if path is not None:
        if not Path(path).is_file():
            raise ValueError(f"{path}: no such variance calibration file")
        if _fitted_for(path) != wanted:
            raise ValueError(f"{path}: fitted for other AEPM or thigh weights than {Path(aepm_weights).name} and "
                             f"{Path(thigh_weights).name}")  # fmt: skip
        return Path(path), load_calibrations(path)
    for shipped in sorted(WEIGHTS_DIR.glob("variance-*.json")):
        if _fitted_for(shipped) == wanted:
            return shipped, load_calibrations(shipped)
    return None, None


def _fitted_for(path: Path) -> tuple[str, str]:
    """The sha256 of the AEPM and thigh weights a calibration file was fitted with."""
    try:
        fitted = json.loads(Path(path).read_text())
        return fitted["aepm_weights"]["sha256"], fitted["thigh_weights"]["sha256"]
    except (OSError, ValueError, KeyError, TypeError):
        raise ValueError(f"{path}: not a variance calibration file") from None
