"""The folders of the shared data: what each file is, its format, rig and category.

Datasets are recognised by the name of the folder they sit in (``h36m``, ``cmu_expmap``,
``cmu_bvh``, ``bandai1``, ``cmu_amc``, ``hdm05``, ``bandai2``); any other file needs its format
given explicitly.
"""

import csv
import os
import re
from dataclasses import dataclass
from functools import cache
from pathlib import Path

DATASETS = ("h36m", "cmu_expmap", "cmu_bvh", "bandai1", "cmu_amc", "hdm05", "bandai2")
_PATTERN = {
    "h36m": "S*/*.txt*", "cmu_expmap": "*/*/*.txt*", "cmu_bvh": "*.bvh*", "bandai1": "*.bvh*",
    "cmu_amc": "*/*.amc*", "hdm05": "*/*.amc*", "bandai2": "*.bvh*",
}  # fmt: skip


@dataclass(frozen=True)
class DatasetFile:
    path: Path
    dataset: str
    format: str
    rig: str | None
    category: str
    # "S5" for Human3.6M, "03" for CMU BVH and AMC, the split folder for CMU exp-map, the actor for
    # HDM05 ("bd"), the style for Bandai
    subject: str
    rate_hz: float | None = None  # a correction of the file's own frame rate, where it is wrong


def _stem(path: Path) -> str:
    return re.sub(r"\.(txt|bvh|amc)(\.(gz|xz))?$", "", path.name)


def describe(path: str | Path) -> DatasetFile | None:
    """What the shared-data file at ``path`` is, or ``None`` if it is in no known dataset folder."""
    path = Path(path)
    parts = path.resolve().parts
    for dataset in DATASETS:
        if dataset not in parts:
            continue
        stem = _stem(path)
        if dataset == "h36m":
            return DatasetFile(path, dataset, "h36m", None, re.sub(r"_\d+$", "", stem), path.parent.name)
        if dataset == "cmu_expmap":
            return DatasetFile(path, dataset, "cmu-expmap", None, path.parent.name, path.parent.parent.name)
        if dataset in ("cmu_bvh", "cmu_amc"):
            subject, _, trial = stem.partition("_")
            index = path.parent.parent / "cmu_index.csv" if dataset == "cmu_bvh" else path.parents[2] / "cmu_index.csv"
            entry = _cmu_index(index).get((int(subject), int(trial))) if subject.isdigit() and trial.isdigit() else None
            description, rate = entry if entry else ("unknown", None)
            if dataset == "cmu_amc":
                return DatasetFile(path, dataset, "amc", "cmu_asf", description, subject, rate)
            return DatasetFile(path, dataset, "bvh", None, description, subject, rate)
        if dataset == "hdm05":
            # HDM_<actor>_<motion>_<take>_<rate>: the motion without its take is the category
            fields = stem.split("_")
            category = fields[2] if len(fields) == 5 else "unknown"
            rate = float(fields[4]) if len(fields) == 5 and fields[4].isdigit() else None
            return DatasetFile(path, dataset, "amc", "hdm05", category, path.parent.name, rate)
        # bandai1 and bandai2: dataset-N_<action>_<style>_<n>, one rig for both
        fields = stem.split("_")
        return DatasetFile(path, dataset, "bvh", "bandai1", fields[1], fields[2] if len(fields) > 3 else "")
    return None


def discover(root: str | Path, dataset: str) -> list[DatasetFile]:
    """Every file of ``dataset`` under the data root, sorted by path."""
    folder = Path(root) / dataset
    files = sorted(folder.glob(_PATTERN[dataset]))
    described = [describe(f) for f in files]
    return [d for d in described if d is not None]


@cache
def _cmu_index(index_path: Path) -> dict[tuple[int, int], tuple[str, float | None]]:
    """(subject, trial) -> (description, frame rate) from the CMU index, where it is present."""
    if not index_path.is_file():
        return {}
    table: dict[tuple[int, int], tuple[str, float | None]] = {}
    with index_path.open(newline="", encoding="utf-8", errors="replace") as handle:
        for row in csv.DictReader(handle):
            try:
                key = (int(row["Subject"]), int(row["Trial #"]))
            except (KeyError, ValueError):
                continue
            rate = row.get("framerate") or ""
            table[key] = (row.get("Motion Description", "").strip(), float(rate) if rate.strip() else None)
    return table


def default_data_root() -> Path | None:
    """``$KNEESTREAM_DATA``, else ``../shared/data`` beside the repository, if it exists."""
    candidates = [
        os.environ.get("KNEESTREAM_DATA"),
        Path(__file__).resolve().parents[1].parent / "shared" / "data",
    ]
    for candidate in candidates:
        if candidate and Path(candidate).is_dir():
            return Path(candidate)
    return None


NO_SHARED_DATA = (
    "no shared data folder found: pass --data DIR, set KNEESTREAM_DATA or put shared/data beside the repository"
)


def require_data_root(given: str | Path | None = None) -> Path:
    """``given``, else ``default_data_root()``; ValueError with one line when there is none."""
    root = given or default_data_root()
    if root is None:
        raise ValueError(NO_SHARED_DATA)
    return Path(root)
