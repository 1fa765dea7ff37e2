"""The person balance of the training draw (aepm/person_balance.py)."""

import numpy as np
import pytest

from aepm.person_balance import person_of_source, person_shares, window_probabilities
from aepm.windows import TokenTrack, WindowSampler


def test_each_persons_share_grows_as_the_square_root_of_their_windows():
    # one person with 400 windows over two recordings, two people with 100 and 25
    people, n_windows = ["a", "b", "a", "c"], [300, 100, 100, 25]
    probabilities = window_probabilities(people, n_windows, 0.5)
    assert probabilities.sum() == pytest.approx(1.0)
    shares = person_shares(people, n_windows, probabilities)
    assert list(shares) == ["a", "b", "c"]
    # shares ∝ sqrt(400), sqrt(100), sqrt(25) = 20, 10, 5: against 400, 100, 25 drawn uniformly
    assert [shares[p] for p in "abc"] == pytest.approx([20 / 35, 10 / 35, 5 / 35])
    # within a person every window alike, whichever recording it is in
    assert probabilities[0] == probabilities[450] != probabilities[350]
    alike = person_shares(people, n_windows, window_probabilities(people, n_windows, 1.0))
    assert [alike[p] for p in "abc"] == pytest.approx([1 / 3] * 3)


def test_the_balance_is_a_positive_power_over_one_person_a_recording():
    with pytest.raises(ValueError, match="positive"):
        window_probabilities(["a"], [10], 0.0)
    with pytest.raises(ValueError, match="one person"):
        window_probabilities(["a", "b"], [10], 0.5)


def test_people_are_named_as_the_folds_name_them_and_unknown_ones_by_their_folder(tmp_path):
    assert person_of_source(str(tmp_path / "h36m" / "S9" / "walking_1.txt")) == "h36m/S9"
    assert person_of_source(str(tmp_path / "cmu_amc" / "07" / "07_01.amc")) == "cmu/07"
    assert person_of_source(str(tmp_path / "cmu_bvh" / "07_01.bvh")) == "cmu/07"
    assert person_of_source(str(tmp_path / "bandai2" / "dataset-2_walk_normal_001.bvh")) == ("bandai2/masculine-normal")
    assert person_of_source(str(tmp_path / "bandai1" / "dataset-1_walk_tired_001.bvh")) == "bandai1/?"
    assert person_of_source(str(tmp_path / "elsewhere" / "take.bvh")) == "other"


def test_a_weighted_epoch_draws_the_small_persons_windows_as_often_as_the_probabilities_say():
    def track(source: str, n_frames: int) -> TokenTrack:
        return TokenTrack(source, "walk", np.zeros((n_frames, 2, 3), np.float32), np.zeros(n_frames))

    tracks = [track("big", 1009), track("small", 19)]  # windows of 10 frames: 1000 and 10
    sampler = WindowSampler(tracks, 10)
    assert sampler.windows_per_source == [1000, 10]
    probabilities = window_probabilities(["big", "small"], sampler.windows_per_source, 0.5)
    starts = np.concatenate(sampler.epoch(0, 20_000, 512, probabilities))
    assert len(starts) == 20_000  # with replacement: more windows than there are
    small = np.mean(np.array(sampler.sources_of(starts)) == "small")
    # shares ∝ sqrt(1000) : sqrt(10), so the small recording has 1 / 11 of the draws, not 1 / 101
    assert small == pytest.approx(1 / 11, abs=0.01)
    uniform = np.concatenate(sampler.epoch(0, 20_000, 512))
    assert len(uniform) == 1010 and len(set(uniform.tolist())) == 1010  # without: each window once
