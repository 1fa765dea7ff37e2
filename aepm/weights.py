"""Saving and loading trained AEPM models: plain tensors and a config, never pickled code."""

import hashlib
import pickle
from pathlib import Path

import torch

from aepm.ensemble import AEPMEnsemble
from aepm.model import AEPM, AEPMConfig

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"


def default_weights(preset: str) -> Path:
    return WEIGHTS_DIR / f"{preset}.pt"


def load_model(path: str | Path) -> AEPM | AEPMEnsemble:
    """An eval-mode model from a ``{"config": ..., "model": state_dict}`` file, or an ensemble from
    a ``{"config": ..., "members": [state_dict, ...]}`` one (aepm/ensemble.py)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such weights file")
    try:
        saved = torch.load(path, weights_only=True, map_location="cpu")
        config = AEPMConfig(**saved["config"])
        states = saved["members"] if "members" in saved else [saved["model"]]
        members = [AEPM(config) for _ in states]
        for member, state in zip(members, states, strict=True):
            member.load_state_dict(state)
        model = AEPMEnsemble(members) if "members" in saved else members[0]
    except (RuntimeError, KeyError, TypeError, ValueError, pickle.UnpicklingError) as error:  # no code runs
        raise ValueError(f"{path}: not an AEPM weights file ({str(error).splitlines()[0][:120]})") from None
    return model.eval()


def sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()
