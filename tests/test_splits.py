from aepm.splits import copies_of_test_files, split_files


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
