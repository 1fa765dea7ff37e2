"""An ensemble of AEPM models of one shape (seeds of one recipe): their knee samples pooled.

Each member gives its N samples of the knee; the ensemble's are all K·N of them, so that its
estimate (their average) is the average of the members' estimates and its spread is the mixture's:
the members' own spread plus their disagreement, which is largest where a new person is least
like the training people. The weights file holds every member's tensors beside one config
(``save_ensemble``); ``aepm.weights.load_model`` reads it back as an ``AEPMEnsemble``.
"""

from pathlib import Path

import torch
from torch import nn

from aepm.model import AEPM, AEPMConfig


class AEPMEnsemble(nn.Module):
    """Members of one config; ``config`` is theirs, so that every caller reads its shape alike."""

    def __init__(self, members: list[AEPM]) -> None:
        super().__init__()
        if len(members) < 2:
            raise ValueError("an ensemble needs at least two members")
        if any(m.config != members[0].config for m in members):
            raise ValueError("an ensemble's members must share one config (window, tokens, span, samples)")
        self.members = nn.ModuleList(members)

    @property
    def config(self) -> AEPMConfig:
        return self.members[0].config


def save_ensemble(member_paths: list[Path], out: Path) -> None:
    """One weights file from the members' ``{"config", "model"}`` files."""
    saved = [torch.load(p, weights_only=True, map_location="cpu") for p in member_paths]
    if any(s["config"] != saved[0]["config"] for s in saved):
        raise ValueError("an ensemble's members must share one config (window, tokens, span, samples)")
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"config": saved[0]["config"], "members": [s["model"] for s in saved]}, out)


def members_of(model: AEPM | AEPMEnsemble) -> list[AEPM]:
    return list(model.members) if isinstance(model, AEPMEnsemble) else [model]
