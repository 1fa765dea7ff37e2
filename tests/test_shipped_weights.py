"""Every shipped model loads safely and still scores what its card says on S5 walking."""

import json

import pytest

from aepm.evaluate import average, estimate_track, score
from aepm.weights import WEIGHTS_DIR, load_model, sha256
from aepm.windows import track_from_file
from fusion.offline import thigh_series
from fusion.thigh_training import load_thigh
from fusion.weights import WEIGHTS_DIR as FUSION_WEIGHTS
from imu_pose.datasets import describe


@pytest.mark.parametrize("name", ["paper", "full", "sparse8", "legs4", "full-stream"])
def test_shipped_model_matches_its_card(data_root, name):
    weights = WEIGHTS_DIR / f"{name}.pt"
    if not weights.exists():
        pytest.skip(f"no shipped {name} model yet")
    card = json.loads(weights.with_suffix(".json").read_text())
    preset = card["preset"]
    assert card["sha256"] == sha256(weights)
    assert weights.stat().st_size < 2_000_000
    model = load_model(weights)
    scores = []
    for name in ("walking_1", "walking_2"):
        file = describe(data_root / f"h36m/S5/{name}.txt.xz")
        scores.append(score(estimate_track(model, track_from_file(file, preset), preset)).as_dict())
    walking = average(scores)
    for measure in ("mean_rmse_deg", "euler3_frame_rms_deg"):  # flexion RMSE, and the paper code's measure
        expected = card["evaluation"]["categories"]["walking"][measure]
        assert walking[measure] == pytest.approx(expected, abs=0.01)


def test_shipped_thigh_estimator_matches_its_card(data_root):
    weights = FUSION_WEIGHTS / "thigh.pt"
    card = json.loads(weights.with_suffix(".json").read_text())
    assert card["sha256"] == sha256(weights) and weights.stat().st_size < 2_000_000
    thigh = load_thigh(weights)
    rmse = []
    for name in ("walking_1", "walking_2"):
        track = track_from_file(describe(data_root / f"h36m/S5/{name}.txt.xz"), "full")
        mean_deg = thigh_series(thigh, track, 25).mean_deg
        rmse.append(float(((mean_deg - track.knee_flexion_deg[24:]) ** 2).mean() ** 0.5))
    expected = card["evaluation"]["categories"]["walking"]["mean_rmse_deg"]
    assert sum(rmse) / 2 == pytest.approx(expected, abs=0.01)
