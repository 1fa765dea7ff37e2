"""``kneestream evaluate --estimator {thigh,fused}`` and ``fit-variance`` refusals, on real recordings
with the shipped AEPM, thigh estimator and variance calibration."""

import json

from aepm.weights import default_weights, load_model
from service.cli import main


def test_evaluate_thigh_and_fused_write_reports_with_calibrated_variances(data_root, tmp_path, capsys):
    recording = str(data_root / "cmu_bvh/06_01.bvh.gz")
    reports = {}
    for estimator in ("aepm", "thigh", "fused"):
        out = tmp_path / f"{estimator}.json"
        args = ["evaluate", recording, "--format", "bvh", "--sensors", "full", "--estimator", estimator]
        assert main([*args, "--report", str(out)]) == 0
        reports[estimator] = json.loads(out.read_text())
        assert reports[estimator]["variance"]["calibration"].endswith("variance-full.json")
        assert len(list((tmp_path / estimator).glob("*.png"))) == 1
    aepm, thigh, fused = (reports[e]["overall"] for e in ("aepm", "thigh", "fused"))
    first_frame = load_model(default_weights("full")).config.n_frames - 1  # AEPM's first window's last
    assert aepm["n_frames"] == thigh["n_frames"] == fused["n_frames"] == 203 - first_frame  # 06_01 at 50 Hz
    assert thigh["euler3_rmse_deg"] is None and aepm["euler3_rmse_deg"] is not None
    assert thigh["best_rmse_deg"] == thigh["mean_rmse_deg"]  # one estimate: it is its own best
    assert 0.0 < reports["fused"]["mean_nis"] < 11.0
    for scores in (aepm, thigh, fused):
        assert 0.0 <= scores["coverage_1sigma"] <= scores["coverage_2sigma"] <= 1.0 and scores["mean_z2"] > 0
    raw = tmp_path / "raw.json"
    assert main(["evaluate", recording, "--format", "bvh", "--sensors", "full", "--variance", "raw",
                 "--report", str(raw)]) == 0  # fmt: skip
    assert json.loads(raw.read_text())["overall"]["mean_rmse_deg"] == aepm["mean_rmse_deg"]
    assert json.loads(raw.read_text())["overall"]["nll"] != aepm["nll"]
    capsys.readouterr()


def test_fusion_commands_fail_in_one_line(data_root, tmp_path, capsys):
    h36m = str(data_root / "h36m/S5/walking_1.txt.xz")
    report = str(tmp_path / "r.json")
    assert main(["evaluate", h36m, "--format", "h36m", "--estimator", "fused", "--report", report]) == 2
    assert "needs a sensor preset" in capsys.readouterr().err
    missing = str(tmp_path / "none.json")
    args = ["evaluate", h36m, "--format", "h36m", "--sensors", "full", "--calibration", missing]
    assert main([*args, "--report", report]) == 2
    assert capsys.readouterr().err.count("\n") == 1
    fold = ["fit-variance", "--data", str(data_root), "--out", str(tmp_path / "v.json")]
    assert main([*fold, "--fold-weights", missing, missing]) == 2  # the validation split has no fold
    assert "--split calibration" in capsys.readouterr().err
    assert main([*fold, "--split", "calibration", "--fold-people", "0"]) == 2
    err = capsys.readouterr().err
    assert "give --fold-weights too" in err and err.count("\n") == 1
    assert main([*fold, "--split", "calibration", "--fold-weights", missing, missing]) == 2
    err = capsys.readouterr().err
    assert "no such weights file" in err and err.count("\n") == 1 and not (tmp_path / "v.json").exists()
