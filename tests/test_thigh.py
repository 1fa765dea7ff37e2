"""The thigh-only estimator: its angles, and that it learns the knee from the thigh on real data."""

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from aepm.splits import split_files
from fusion.thigh import ThighConfig, ThighEstimator, ThighRegressor, thigh_angles_rad
from fusion.thigh_training import ThighTrainSettings, estimate_thigh, load_thigh, thigh_track, train_thigh


def test_thigh_angles_are_flexion_and_lean_whatever_the_heading():
    flexed = Rotation.from_rotvec([[-np.radians(30.0), 0.0, 0.0], [-np.radians(95.0), 0.0, 0.0]])  # hip flexion
    leaning = Rotation.from_rotvec([[0.0, 0.0, np.radians(10.0)]])
    np.testing.assert_allclose(np.degrees(thigh_angles_rad(flexed.as_quat())), [[30.0, 0.0], [95.0, 0.0]], atol=1e-9)
    np.testing.assert_allclose(np.degrees(thigh_angles_rad(leaning.as_quat())), [[0.0, 10.0]], atol=1e-9)
    turned = Rotation.from_rotvec([[0.0, 2.0, 0.0]]) * flexed
    np.testing.assert_allclose(thigh_angles_rad(turned.as_quat()), thigh_angles_rad(flexed.as_quat()), atol=1e-9)


def test_thigh_estimator_learns_the_knee_from_the_thigh(data_root, tmp_path):
    settings = ThighTrainSettings(data_root=str(data_root), run_dir=str(tmp_path), steps=600, datasets=("cmu_bvh",))
    summary = train_thigh(settings)
    model = load_thigh(tmp_path / "thigh.pt")
    errors, spreads = [], []
    for file in split_files(data_root, "validation", ("cmu_bvh",)):
        track = thigh_track(file)
        mean, variance = estimate_thigh(model, track)
        assert np.all(np.isfinite(mean)) and np.all(variance > 0)
        errors.append(mean - track.knee_flexion_deg[24:])
        spreads.append(track.knee_flexion_deg[24:] - track.knee_flexion_deg[24:].mean())
    rmse, constant = (float(np.sqrt(np.mean(np.concatenate(a) ** 2))) for a in (errors, spreads))
    assert abs(rmse - summary["best_validation"]["rmse_deg"]) < 0.01
    assert rmse < 0.7 * constant, (rmse, constant)
    assert str(data_root) not in (tmp_path / "thigh.json").read_text()  # no machine's path in the run's card


def test_the_serving_path_equals_the_regressor():
    """The compiled path, as the service runs the estimator, against torch's forward on random windows."""
    model = ThighRegressor(ThighConfig()).eval()
    torch.manual_seed(0)
    with torch.no_grad():
        for parameter in model.parameters():
            parameter.normal_(0.0, 0.3)
    windows = np.random.default_rng(0).normal(size=(5, 25, 3)).astype(np.float32)
    with torch.no_grad():
        mean, logvar = model(torch.from_numpy(windows))
    served = np.array(ThighEstimator(model).estimate_windows(windows))
    np.testing.assert_allclose(served[:, 0], mean.numpy(), rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(served[:, 1], np.exp(logvar.numpy()), rtol=1e-4)
    assert ThighEstimator(model).estimate_window(windows[2]) == pytest.approx(tuple(served[2]), rel=1e-5)


def test_a_left_out_fold_neither_trains_nor_chooses_the_thigh_estimator(data_root):
    from aepm.splits import person_fold_files, person_of
    from fusion.thigh_training import thigh_training_files

    settings = ThighTrainSettings(data_root=str(data_root), hold_out_calibration=True, leave_out_fold=0)
    train, validation = thigh_training_files(settings)
    fold_people = {person_of(f) for f in person_fold_files(data_root, 0, settings.datasets)}
    assert fold_people and not fold_people & {person_of(f) for f in train + validation}
    everyone, _ = thigh_training_files(ThighTrainSettings(data_root=str(data_root), hold_out_calibration=True))
    assert fold_people <= {person_of(f) for f in everyone}  # without the flag they train
