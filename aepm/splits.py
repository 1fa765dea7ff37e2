"""Train, validation and test files per dataset, as laid down in ``splits.toml``.

A file is in exactly one of train, validation and test: test wins over validation, validation
over train, and the exclusions (leaks of test subjects, copies of test files) remove a file from
train, validation and calibration alike. The ``calibration`` split is subjects held out of
training when asked (``hold_out``), for recalibrating variances on people the model never saw; it
may overlap validation, never test. The ``fold`` split is further subjects that only fold models
hold out (``hold_out_fold``), whose errors on them widen that recalibration to more than one new
person.
"""

import hashlib
import tomllib
from fnmatch import fnmatch
from functools import cache
from importlib import resources
from pathlib import Path

from imu_pose.datasets import DATASETS, DatasetFile, discover

SPLITS = ("train", "validation", "test", "calibration", "fold")
N_PERSON_FOLDS = 3


def _rules() -> dict:
    return tomllib.loads(resources.files("aepm").joinpath("splits.toml").read_text())


def split_files(
    root: str | Path,
    split: str,
    datasets: tuple[str, ...] = DATASETS,
    *,
    hold_out: bool = False,
    hold_out_fold: bool = False,
    leave_out_fold: int | None = None,
) -> list[DatasetFile]:
    """The files of ``split`` in ``datasets`` under the data root (missing folders give none);
    ``hold_out``: the calibration split's files leave train; ``hold_out_fold`` (a fold model): the
    calibration and the fold split's files both leave train; ``leave_out_fold``: that person fold's
    files leave train and validation."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; choose one of {', '.join(SPLITS)}")
    rules = _rules()
    if leave_out_fold is not None:
        left_out = {f.path for f in person_fold_files(root, leave_out_fold, datasets)}
        kept = split_files(root, split, datasets, hold_out=hold_out, hold_out_fold=hold_out_fold)
        return kept if split in ("test", "calibration", "fold") else [f for f in kept if f.path not in left_out]
    chosen: list[DatasetFile] = []
    for dataset in datasets:
        rule = rules[dataset]
        folder = Path(root) / dataset
        for file in discover(root, dataset):
            relative = file.path.relative_to(folder).as_posix()
            in_split = {key: any(fnmatch(relative, p) for p in rule.get(key, [])) for key in ("calibration", "fold")}
            if split in in_split:
                excluded = any(fnmatch(relative, pattern) for pattern in rule.get("exclude", []))
                if in_split[split] and not excluded and _split_of(relative, rule) != "test":
                    chosen.append(file)
            elif _split_of(relative, rule) == split:
                calibration_out = (hold_out or hold_out_fold) and in_split["calibration"]
                left_out = calibration_out or (hold_out_fold and in_split["fold"])
                if not (left_out and split == "train"):
                    chosen.append(file)
    return chosen


def person_fold_files(root: str | Path, fold: int, datasets: tuple[str, ...] = DATASETS) -> list[DatasetFile]:
    """The files of person fold ``fold`` (0 to N_PERSON_FOLDS - 1) in ``datasets``: its people's
    train and validation files, never a test, calibration or excluded file."""
    if not 0 <= fold < N_PERSON_FOLDS:
        raise ValueError(f"person fold {fold} does not exist; choose 0 to {N_PERSON_FOLDS - 1}")
    rules = _rules()
    chosen: list[DatasetFile] = []
    for dataset in datasets:
        rule = rules[dataset]
        patterns = rule.get("person_folds", [[]] * N_PERSON_FOLDS)[fold]
        folder = Path(root) / dataset
        for file in discover(root, dataset):
            relative = file.path.relative_to(folder).as_posix()
            calibration = any(fnmatch(relative, p) for p in rule.get("calibration", []))
            in_fold = any(fnmatch(relative, p) for p in patterns)
            if in_fold and not calibration and _split_of(relative, rule) in ("train", "validation"):
                chosen.append(file)
    return chosen


def person_of(file: DatasetFile) -> str | None:
    """Who is recorded in ``file``, as the folds name people: ``h36m/S9``, ``cmu/07`` (one person in
    cmu_bvh and cmu_amc alike), ``hdm05/bd``, ``bandai2/masculine-normal`` (an actor by the style
    group ``splits.toml`` gives it); None where the data do not say (cmu_expmap's folders,
    bandai1's styles)."""
    if file.dataset in ("cmu_bvh", "cmu_amc"):
        return f"cmu/{file.subject}"
    if file.dataset in ("h36m", "hdm05"):
        return f"{file.dataset}/{file.subject}"
    actor = _actors(file.dataset).get(file.subject)
    return f"{file.dataset}/{actor}" if actor else None


@cache
def _actors(dataset: str) -> dict[str, str]:
    """Style -> actor, for a dataset whose files name styles and ``splits.toml`` the actor behind each."""
    groups = _rules().get(dataset, {}).get("actors", {})
    return {style: actor for actor, styles in groups.items() for style in styles}


def _split_of(relative: str, rule: dict) -> str | None:
    def matches(key: str) -> bool:
        return any(fnmatch(relative, pattern) for pattern in rule.get(key, []))

    if matches("test"):
        return "test"
    if matches("exclude"):
        return None
    if matches("validation"):
        return "validation"
    if matches("train"):
        return "train"
    return None


def copies_of_test_files(root: str | Path, datasets: tuple[str, ...] = DATASETS) -> dict[Path, list[Path]]:
    """Test files whose bytes other files of the data repeat (sha256), with those copies. A model
    trained on a copy has seen the test file: ``splits.toml`` excludes the known copies, and a
    model trained before has no figure on unseen data for such a file."""

    def digest(path: Path) -> str:
        return hashlib.sha256(path.read_bytes()).hexdigest()

    test = {file.path: digest(file.path) for file in split_files(root, "test", datasets)}
    by_digest: dict[str, list[Path]] = {}
    for dataset in datasets:
        for file in discover(root, dataset):
            if file.path not in test:
                by_digest.setdefault(digest(file.path), []).append(file.path)
    return {path: by_digest[d] for path, d in test.items() if d in by_digest}
