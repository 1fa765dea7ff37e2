import gzip
import hashlib
import lzma

import numpy as np

from aepm.splits import N_PERSON_FOLDS, copies_of_test_files, person_fold_files, split_files
from imu_pose.datasets import discover
from imu_pose.expmap_skeletons import CMU_EXPMAP_SKELETON
from imu_pose.textfile import read_text


def test_splits_are_disjoint_and_keep_test_subjects_out(data_root):
    train = split_files(data_root, "train")
    validation = split_files(data_root, "validation")
    test = split_files(data_root, "test")
    paths = [set(f.path for f in s) for s in (train, validation, test)]
    assert not (paths[0] & paths[1]) and not (paths[0] & paths[2]) and not (paths[1] & paths[2])
    h36m_test = {f.subject for f in test if f.dataset == "h36m"}
    assert h36m_test == {"S5"}
    assert {f.subject for f in train if f.dataset == "h36m"} == {"S1", "S6", "S7", "S8", "S9", "S11"}
    assert {f.subject for f in test if f.dataset == "cmu_bvh"} == {"03", "06"}
    fit = train + validation
    assert not [f for f in fit if f.dataset == "cmu_bvh" and f.subject in ("03", "06")]
    # Leaks of test subject 6 in the exp-map copy never train or validate.
    leaked = [
        f
        for f in fit
        if f.dataset == "cmu_expmap" and ("basketball" in f.category or f.path.name.startswith("walking_3."))
    ]
    assert not leaked
    # Validation comes from training subjects only.
    assert {f.subject for f in validation if f.dataset == "h36m"} <= {"S1", "S6", "S7", "S8", "S9", "S11"}
    assert len(test) == 27 and len([f for f in test if f.dataset == "h36m"]) == 24


def test_calibration_subjects_leave_training_only_when_held_out(data_root):
    calibration = {f.path for f in split_files(data_root, "calibration")}
    assert {f.subject for f in split_files(data_root, "calibration") if f.dataset == "h36m"} == {"S11"}
    assert not calibration & {f.path for f in split_files(data_root, "test")}
    held_out_train = {f.path for f in split_files(data_root, "train", hold_out=True)}
    assert not calibration & held_out_train
    assert calibration & {f.path for f in split_files(data_root, "train")}  # the paper's split keeps S11
    assert held_out_train < {f.path for f in split_files(data_root, "train")}


def test_no_split_but_test_holds_a_test_files_bytes(data_root):
    copies = copies_of_test_files(data_root)
    # the Human3.6M copies found on 2026-12-14: S5 posing (S6's), smoking (S8's), sittingdown_2 (S11's)
    assert {path.name for path in copies} >= {"posing_1.txt.xz", "smoking_2.txt.xz", "sittingdown_2.txt.xz"}
    held = {path for copy_paths in copies.values() for path in copy_paths}
    for split in ("train", "validation", "calibration"):
        assert not held & {f.path for f in split_files(data_root, split)}, f"{split} holds copies of test files"


def test_fold_subjects_leave_training_only_for_fold_models(data_root):
    fold = {f.path for f in split_files(data_root, "fold")}
    assert {f.subject for f in split_files(data_root, "fold") if f.dataset == "h36m"} == {"S1"}
    calibration = {f.path for f in split_files(data_root, "calibration")}
    assert not fold & calibration and not fold & {f.path for f in split_files(data_root, "test")}
    fold_train = {f.path for f in split_files(data_root, "train", hold_out_fold=True)}
    assert not fold_train & (fold | calibration)  # a fold model sees neither group of subjects
    assert fold <= {f.path for f in split_files(data_root, "train", hold_out=True)}  # the shipped models do
    assert fold_train < {f.path for f in split_files(data_root, "train", hold_out=True)}


def test_person_folds_are_disjoint_people_and_leave_training_only(data_root):
    test = {f.path for f in split_files(data_root, "test")}
    calibration = {f.path for f in split_files(data_root, "calibration")}
    train = {f.path for f in split_files(data_root, "train", hold_out=True)}
    people_seen: dict[str, int] = {}
    for fold in range(N_PERSON_FOLDS):
        files = person_fold_files(data_root, fold)
        assert files and not {f.path for f in files} & (test | calibration)
        for file in files:  # a person is in one fold only, across datasets (CMU's BVH and AMC alike)
            assert people_seen.setdefault(_person(file), fold) == fold, _person(file)
        left = {f.path for f in split_files(data_root, "train", hold_out=True, leave_out_fold=fold)}
        assert left == train - {f.path for f in files}  # the fold's people and nothing else leave
        assert split_files(data_root, "test", leave_out_fold=fold) == split_files(data_root, "test")
    assert {"h36m S1", "h36m S6", "h36m S7", "h36m S8", "h36m S9", "bandai2 actor A"} <= set(people_seen)
    assert "bandai2 actor B" not in people_seen and "h36m S11" not in people_seen  # target and calibration groups


NEW_DATASETS = ("cmu_amc", "hdm05", "bandai2")
# Bandai dataset-2's actors, by the style groups its root offsets fall into (data README).
BANDAI2_ACTOR = {"masculine": "A", "normal": "A", "feminine": "B", "youthful": "B"}
# Sides that must not share a capture; validation and calibration may (CMU 16 is both).
APART = [("train", "validation"), ("train", "test"), ("train", "calibration"), ("validation", "test"),
         ("calibration", "test")]  # fmt: skip


def _person(file):
    if file.dataset in ("cmu_bvh", "cmu_amc"):
        return f"cmu {file.subject}"
    if file.dataset == "bandai2":
        return f"bandai2 actor {BANDAI2_ACTOR[file.subject]}"
    return f"{file.dataset} {file.subject}"


def test_every_new_file_is_in_exactly_one_split_by_person(data_root):
    sides = {}
    for split in ("train", "validation", "test"):
        for file in split_files(data_root, split, (*NEW_DATASETS, "cmu_bvh")):
            sides.setdefault(file.path, []).append(split)
    files = [file for dataset in (*NEW_DATASETS, "cmu_bvh") for file in discover(data_root, dataset)]
    assert len([f for f in files if f.dataset in NEW_DATASETS]) == 68 + 288 + 1651
    assert [f.path for f in files if len(sides.get(f.path, [])) != 1] == []
    by_person = {}
    for file in files:
        by_person.setdefault(_person(file), set()).add(sides[file.path][0])
    assert {person: s for person, s in by_person.items() if len(s) > 1} == {}
    assert by_person["hdm05 tr"] == {"validation"} and by_person["bandai2 actor B"] == {"validation"}
    assert by_person["cmu 16"] == by_person["cmu 35"] == {"validation"}
    assert by_person["cmu 03"] == by_person["cmu 06"] == {"test"}
    calibration = {_person(f) for f in split_files(data_root, "calibration", (*NEW_DATASETS, "cmu_bvh"))}
    assert calibration == {"cmu 16"}


def _content_digest(path):
    """sha256 of the decompressed bytes: a copy recompressed (gzip against xz) is still a copy."""
    data = path.read_bytes()
    if data.startswith(b"\x1f\x8b"):
        data = gzip.decompress(data)
    elif data.startswith(b"\xfd7zXZ\x00"):
        data = lzma.decompress(data)
    return hashlib.sha256(data).hexdigest()


def _right_knee_fingerprints(data_root):
    """(subject, trial) of each cmu_expmap file that is a cmu_amc capture: its right-knee angle (the
    ASF's one-DOF rtibia value, the magnitude of the exp-map's r_knee row) agrees over 100 frames
    to 0.01 deg. Read from the text, for speed: only the first frames matter."""
    amc = {}
    for file in discover(data_root, "cmu_amc"):
        lines = read_text(file.path).splitlines()
        knee = [abs(float(line.split()[1])) for line in lines if line.startswith("rtibia ")][:100]
        amc[file.path.name.split(".")[0]] = np.array(knee)
    column = 3 * (1 + CMU_EXPMAP_SKELETON.index("r_knee"))
    found = {}
    for file in discover(data_root, "cmu_expmap"):
        rows = read_text(file.path).splitlines()[1:101]  # the exp-map copy repeats the first frame
        knee = np.degrees([np.linalg.norm([float(v) for v in row.split(",")[column : column + 3]]) for row in rows])
        for trial, curve in amc.items():
            if len(curve) == len(knee) == 100 and np.max(np.abs(curve - knee)) < 0.01:
                found[file.path] = tuple(trial.split("_"))
    return found


def test_no_capture_lands_on_two_sides(data_root):
    """By content (the same bytes, however compressed) and by CMU trial (the same subject and trial
    in cmu_bvh, cmu_amc and, found by its knee curve, cmu_expmap)."""
    expmap_trials = _right_knee_fingerprints(data_root)
    assert len(expmap_trials) >= 30  # 33 on 2027-01-06: walking and walking_extra of ten subjects
    sides = {}
    for split in ("train", "validation", "test", "calibration"):
        # train as the calibrated models see it: the calibration split's people held out
        for file in split_files(data_root, split, hold_out=split == "train"):
            keys = [("content", _content_digest(file.path))]
            if file.dataset in ("cmu_bvh", "cmu_amc"):
                keys.append(("cmu trial", tuple(file.path.name.split(".")[0].split("_"))))
            elif file.path in expmap_trials:
                keys.append(("cmu trial", expmap_trials[file.path]))
            for key in keys:
                sides.setdefault(key, {}).setdefault(split, []).append(file.path.name)
    clashes = {key: held for key, held in sides.items() if any(a in held and b in held for a, b in APART)}
    assert clashes == {}, f"captures on two sides: {list(clashes.items())[:3]}"


def test_person_of_names_people_as_the_folds_do():
    from pathlib import Path

    from aepm.splits import person_of
    from imu_pose.datasets import DatasetFile

    def file(dataset: str, subject: str) -> DatasetFile:
        return DatasetFile(Path("x"), dataset, "bvh", None, "walk", subject)

    assert person_of(file("h36m", "S9")) == "h36m/S9"
    assert person_of(file("cmu_bvh", "07")) == person_of(file("cmu_amc", "07")) == "cmu/07"
    assert person_of(file("hdm05", "bd")) == "hdm05/bd"
    assert person_of(file("bandai2", "masculine")) == person_of(file("bandai2", "normal")) == "bandai2/masculine-normal"
    assert person_of(file("bandai2", "youthful")) == "bandai2/feminine-youthful"
    assert person_of(file("cmu_expmap", "train")) is None and person_of(file("bandai1", "tired")) is None


def test_person_fold_captures_hold_each_capture_of_the_fold_once(data_root):
    from aepm.splits import person_of
    from aepm.train import DEFAULT_DATASETS
    from fusion.fit_variance import person_fold_captures

    captures = person_fold_captures(data_root, 0)
    keys = [(person_of(f), f.path.name.split(".")[0]) for f in captures]
    assert len(keys) == len(set(keys))  # a CMU take read as BVH and as AMC counts once
    everything = person_fold_files(data_root, 0, DEFAULT_DATASETS)
    assert set(keys) == {(person_of(f), f.path.name.split(".")[0]) for f in everything}
    assert len(everything) > len(captures)  # there were copies to drop (CMU 07 in both formats)
    assert {person_of(f) for f in captures} == {"h36m/S1", "h36m/S9", "cmu/07", "cmu/12", "cmu/32", "cmu/38"}
