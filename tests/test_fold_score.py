"""The fold score (aepm/fold_score.py): each recording's RMSE of the mean estimate on the frames
asked for, the same frames for models of different context."""

import numpy as np
import torch

from aepm.evaluate import estimate_track
from aepm.fold_score import fold_errors_deg, summarise
from aepm.model import AEPM
from aepm.splits import person_fold_files
from aepm.train import TrainSettings
from aepm.windows import track_from_file


def _model(**options: int) -> AEPM:
    torch.manual_seed(0)
    return AEPM(TrainSettings(preset="full", temporal_span=7, **options).model_config()).eval()


def test_the_fold_score_is_each_files_rmse_on_the_frames_asked_for(data_root):
    model, long_context = _model(), _model(window_frames=57)
    files = [f for f in person_fold_files(data_root, 0, ("cmu_amc",)) if f.subject == "07"][:2]
    with torch.no_grad():
        from_56 = fold_errors_deg([model], "full", data_root, 0, ("cmu_amc",), first_frame=56)
        default = fold_errors_deg([model], "full", data_root, 0, ("cmu_amc",))
        mixed = fold_errors_deg([model, long_context], "full", data_root, 0, ("cmu_amc",))
        for file in files:
            track = track_from_file(file, "full")
            estimate = estimate_track(model, track, "full")  # frames 24 on
            error = estimate.mean_deg - estimate.truth_deg
            rmse_from_24, rmse_from_56 = np.sqrt(np.mean(error**2)), np.sqrt(np.mean(error[32:] ** 2))
            assert rmse_from_24 in default["cmu_amc"][file.category]
            assert rmse_from_56 in from_56["cmu_amc"][file.category]
            assert rmse_from_24 != rmse_from_56
    assert len(mixed["cmu_amc"]["walk"]) == len(from_56["cmu_amc"]["walk"])  # the same files, frames 56 on
    summary = summarise(from_56)["cmu_amc"]
    assert summary["files"] == sum(len(v) for v in from_56["cmu_amc"].values())
    assert summary["mean_over_categories_deg"] == np.mean([np.mean(v) for v in from_56["cmu_amc"].values()])
