"""How often each training recording's windows are drawn, so that no one person fills an epoch.

Why: the training frames are far from one a person. With fold 1 left out, one Bandai dataset-2
actor has about 40 % of them and each CMU subject well under 1 %, so a window drawn at random is
mostly that actor's body and style. A new wearer is one more person, so what the model learns of
people is learnt from a handful of them. Drawing a window with probability proportional to
``(its person's windows) ** -power`` gives each person a share of the epoch proportional to their
windows ** (1 - power): at power 0.5, a person with 100 times the data has 10 times the share, not
100. Power 1 would give every person the same share, and repeat a CMU subject's few walks hundreds
of times an epoch. The power is fixed before the lever is scored (docs/results/levers.md).

Files whose person the data do not name (``cmu_expmap``'s folders, ``bandai1``'s styles) count as
one person per dataset folder: their people are unknown, and likely few.
"""

from collections import Counter

import numpy as np

from aepm.splits import person_of
from imu_pose.datasets import describe


def person_of_source(source: str) -> str:
    """Who a training recording shows, as the folds name people; ``<dataset>/?`` where the data do
    not say, ``other`` for a file outside the shared-data folders."""
    file = describe(source)
    if file is None:
        return "other"
    return person_of(file) or f"{file.dataset}/?"


def window_probabilities(people: list[str], n_windows: list[int], power: float) -> np.ndarray:
    """(ΣW,) the probability of drawing each window of recordings with these people and window
    counts, in their order: ∝ (the person's windows) ** -power, summing to one."""
    if power <= 0:
        raise ValueError("the balance's power must be positive (0 is no balance: draw uniformly)")
    if len(people) != len(n_windows):
        raise ValueError("one person per recording")
    windows_of = Counter()
    for person, count in zip(people, n_windows, strict=True):
        windows_of[person] += count
    per_window = np.concatenate(
        [np.full(count, float(windows_of[person]) ** -power) for person, count in zip(people, n_windows, strict=True)]
    )
    return per_window / per_window.sum()


def person_shares(people: list[str], n_windows: list[int], probabilities: np.ndarray) -> dict[str, float]:
    """Each person's share of the drawn windows under ``probabilities`` (the training log's record)."""
    shares: Counter[str] = Counter()
    offset = 0
    for person, count in zip(people, n_windows, strict=True):
        shares[person] += float(probabilities[offset : offset + count].sum())
        offset += count
    return dict(shares.most_common())
