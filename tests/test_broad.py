"""The leave-one-trial-out choice of the orientation filter's settings on BROAD (issue 26)."""

import numpy as np
import pytest
from vqf import VQF

from imu_pose.broad import (
    TAU_ACC_6,
    VQF_DEFAULTS,
    leave_one_trial_out,
    load_trial,
    orientation_error,
    settings_grid,
    shipped_choice,
    vqf_defaults_wxyz,
)
from imu_pose.orientation import OrientationSettings, estimate


def test_each_fold_chooses_on_the_other_trials_only():
    # settings 1 is best on trial 0 alone, settings 0 on the others: a fold never sees its own trial
    total = np.array([[3.0, 1.0, 1.0, 1.0], [0.1, 2.0, 2.0, 2.0], [1.0, 1.0, 1.0, 1.0]])
    np.testing.assert_array_equal(leave_one_trial_out(total), [0, 2, 2, 2])
    assert leave_one_trial_out(np.ones((3, 2))).tolist() == [0, 0]  # ties: the earlier settings
    with pytest.raises(ValueError, match="two trials"):
        leave_one_trial_out(np.ones((3, 1)))


def test_the_rule_ships_the_most_chosen_only_past_the_margin():
    chosen = np.array([2, 2, 1, 2])
    assert shipped_choice(chosen, cv_mean_deg=2.0, defaults_mean_deg=2.2, margin_deg=0.05) == 2
    assert shipped_choice(chosen, cv_mean_deg=2.17, defaults_mean_deg=2.2, margin_deg=0.05) == 0
    assert shipped_choice(np.array([1, 2]), cv_mean_deg=1.0, defaults_mean_deg=2.2, margin_deg=0.05) == 1


def test_the_grid_holds_vqfs_defaults_first_then_tau_acc_6_and_what_ships():
    grid = settings_grid()
    assert grid[:2] == [VQF_DEFAULTS, TAU_ACC_6] and len(set(grid)) == len(grid) == 120
    assert OrientationSettings() in grid
    library = VQF(0.01).params
    assert all(library[key] == value for key, value in VQF_DEFAULTS.vqf_params().items())


def test_the_shipped_settings_on_a_broad_trial(data_root):
    """Trial 05, the cross-validated table's figures (docs/results/front-end.md): 0.83 deg shipped,
    0.99 with VQF's defaults, which kneestream's VQF_DEFAULTS reproduces exactly."""
    trial = load_trial(data_root / "broad/05_undisturbed_slow_rotation_with_breaks_B.mat")
    ours = estimate(trial.gyr_rad_s, trial.acc_m_s2, trial.mag, trial.rate_hz)
    assert orientation_error(ours, trial).total_deg == pytest.approx(0.83, abs=0.005)
    defaults = estimate(trial.gyr_rad_s, trial.acc_m_s2, trial.mag, trial.rate_hz, settings=VQF_DEFAULTS)
    np.testing.assert_allclose(defaults, vqf_defaults_wxyz(trial), atol=1e-12)
    assert orientation_error(defaults, trial).total_deg == pytest.approx(0.99, abs=0.005)
