"""Recorded suits: the three readers end to end on synthetic suits written as the exports are, their
one-line errors, and a recorded suit replayed through a live daemon equal to ``evaluate --suit``."""

import json

import numpy as np
import pytest

from aepm.weights import default_weights, load_model
from fusion.thigh import ThighEstimator
from fusion.thigh_training import load_thigh
from fusion.weights import default_thigh_weights
from imu_pose.datasets import describe
from imu_pose.noise import NOISE_PROFILES
from imu_pose.presets import PRESETS
from imu_pose.readers.suit_recording import read_suit
from imu_pose.recording import load_recording
from imu_pose.suit_writer import ExportOptions, write_synthetic_suit
from imu_pose.synthetic import synthesize
from service.cli import main
from service.loopback import AS_FAST_AS_POSSIBLE, LoopbackDaemon
from service.suit_evaluation import run_suit
from service.suit_replay import suit_messages

WALK = "bandai1/dataset-1_walk_normal_001.bvh.gz"
TICK_S = {"xsens-mt": 1e-4, "movella-dot": 1e-6, "csv": 1e-9}  # what each format's time resolves
TRIM = {"l_shank": (0.5, 0.3)}  # a file that starts later and ends sooner than the others


@pytest.fixture(scope="module")
def walk(data_root):
    file = describe(data_root / WALK)
    recording = load_recording(file.path, file.format, file.rig, rate_hz=file.rate_hz)
    suit = synthesize(recording, PRESETS["legs4"].segments, noise=NOISE_PROFILES["mems"], seed=1, protocol="stand-walk")
    return recording, suit


def _written(walk, tmp_path, file_format):
    recording, suit = walk
    return write_synthetic_suit(suit, recording, tmp_path / file_format, file_format, "stand-walk",
                                ExportOptions(trim_s=TRIM))  # fmt: skip


@pytest.mark.parametrize("file_format", ["xsens-mt", "movella-dot", "csv"])
def test_a_written_suit_reads_back_on_one_clock(walk, tmp_path, file_format):
    _, suit = walk
    recording = read_suit(_written(walk, tmp_path, file_format))  # both counters wrap inside (ExportOptions)
    assert recording.rate_hz == 100.0 and recording.suit.calibration == "stand-walk"
    zero_s = min(s.t_s[0] for s in suit.streams.values())  # the recording's time 0: its earliest sample
    for segment, written in suit.streams.items():
        late_s, early_s = TRIM.get(segment, (0.0, 0.0))
        kept = (written.t_s >= written.t_s[0] + late_s) & (written.t_s <= written.t_s[-1] - early_s)
        read = recording.streams[segment]
        assert len(read.t_s) == kept.sum()  # dropped samples stay gaps
        np.testing.assert_allclose(
            read.t_s, written.t_s[kept] - zero_s, atol=TICK_S[file_format] + 1e-9
        )  # both ends rounded
        np.testing.assert_allclose(read.gyr_rad_s, written.gyr_rad_s[kept], rtol=1e-8, atol=1e-9)
        np.testing.assert_allclose(read.acc_m_s2, written.acc_m_s2[kept], rtol=1e-8, atol=1e-8)
        np.testing.assert_allclose(read.mag, written.mag_ut[kept], rtol=1e-8, atol=1e-8)


def _cell(line: int, column: int, value, delimiter: str = "\t"):
    """An edit of an export's lines: the cell at (1-based) ``line`` and ``column`` set to ``value(lines)``."""

    def edit(lines: list[str]) -> None:
        cells = lines[line - 1].split(delimiter)
        cells[column] = value(lines)
        lines[line - 1] = delimiter.join(cells)

    return edit


def _swap(a: int, b: int):
    def edit(lines: list[str]) -> None:
        lines[a - 1], lines[b - 1] = lines[b - 1], lines[a - 1]

    return edit


def _replace(line: int, old: str, new: str):
    def edit(lines: list[str]) -> None:
        lines[line - 1] = lines[line - 1].replace(old, new)

    return edit


# xsens-mt: 5 comment lines, the header on line 6; movella-dot: 6 metadata lines, the header on 7
@pytest.mark.parametrize(
    ("file_format", "edit", "expected"),
    [
        ("xsens-mt", _cell(8, 1, lambda _: "abc"), "pelvis.txt:8: column SampleTimeFine: 'abc' is no number"),
        ("xsens-mt", _cell(9, 6, lambda _: ""), None),  # an empty gyroscope cell: a dropped sample, no error
        ("xsens-mt", _replace(6, "Gyr_X", "Gyr_Q"), "pelvis.txt:6: no column Gyr_X in the header row"),
        ("xsens-mt", _replace(2, "100.0Hz", "60.0Hz"), "pelvis.txt:2: column SampleTimeFine: the time stamps' median"),
        ("movella-dot", _cell(12, 1, lambda lines: lines[9].split(",")[1], ","),
         "pelvis.csv:12: column SampleTimeFine: the counter goes back"),
        ("csv", _swap(3, 4), "pelvis.csv:4: column time_ms: the time goes back"),
    ],
)  # fmt: skip
def test_a_malformed_export_fails_in_one_line_naming_file_line_and_column(walk, tmp_path, capsys, file_format, edit,
                                                                          expected):  # fmt: skip
    suit_file = _written(walk, tmp_path, file_format)
    export = suit_file.parent / ("pelvis.txt" if file_format == "xsens-mt" else "pelvis.csv")
    lines = export.read_text().splitlines()
    edit(lines)
    export.write_text("\n".join(lines) + "\n")
    code = main(["inspect", "--suit", str(suit_file)])
    output = capsys.readouterr()
    if expected is None:
        assert code == 0 and "pelvis" in output.out
        assert len(read_suit(suit_file).streams["pelvis"].t_s) == len(lines) - 7  # one sample fewer
        return
    assert code == 2 and output.err.count("\n") == 1 and expected in output.err, output.err


def test_a_bad_suit_file_fails_in_one_line(tmp_path, capsys):
    suit_file = tmp_path / "suit.toml"
    suit_file.write_text('format = "xsens"\n[sensors]\npelvis = "p.txt"\n')
    assert main(["inspect", "--suit", str(suit_file)]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "format is 'xsens': one of xsens-mt, movella-dot, csv" in error


def test_replay_checks_its_input_before_waiting_for_a_daemon(capsys):
    assert main(["replay", "/nonexistent.bvh", "--format", "bvh"]) == 2  # no daemon runs: it would wait 20 s
    assert "/nonexistent.bvh: no such file" in capsys.readouterr().err


def test_a_recorded_suit_live_equals_evaluate_suit(walk, tmp_path, capsys):
    suit_file = _written(walk, tmp_path, "xsens-mt")
    recording = read_suit(suit_file)
    model = load_model(default_weights("legs4"))
    thigh = load_thigh(default_thigh_weights())
    daemon = LoopbackDaemon(model, "rec", thigh=thigh, sensors="legs4", calibration_protocol="stand-walk",
                            input_timeout_s=3.0, **AS_FAST_AS_POSSIBLE)  # fmt: skip
    try:
        daemon.send(suit_messages("rec", recording, 5))
    finally:
        status = daemon.close()
    offline = run_suit(recording, "legs4", model, ThighEstimator(thigh), None, 5)
    assert status["calibration_protocol"] == "stand-walk" and not offline.refusals
    live = {round(e.t * 50): e for e in daemon.estimates if e.status not in ("calibrating", "no_input")}
    assert len(offline.estimates) > 200 and len(live) >= len(offline.estimates) - 2
    differences = [live[round(e.t * 50)].angle_deg - e.angle_deg for e in offline.estimates if round(e.t * 50) in live]
    assert np.abs(differences).max() < 1e-4
    # and the command scores the same pipeline against the truth the writer put beside the suit
    report_path = tmp_path / "r.json"
    assert main(["evaluate", "--suit", str(suit_file), "--truth", str(suit_file.parent / "truth.csv"),
                 "--sensors", "legs4", "--estimator", "fused", "--report", str(report_path)]) == 0  # fmt: skip
    report = json.loads(report_path.read_text())
    frames = report["frames"]
    assert frames["scored"] > 200 and frames["before_first_estimate"] > 200  # 3 s still, 2 s walk, 0.5 s window
    assert frames["status_share"]["ok"] > 0.9 and report["calibration"]["stand_walk"]["walk_s"][0] > 2.9
    truth = np.loadtxt(suit_file.parent / "truth.csv", delimiter=",", skiprows=1)
    # A broken front end or a wrong calibration gives at least the spread of the truth (a constant).
    assert report["overall"]["mean_rmse_deg"] < 0.85 * np.std(truth[:, 1])
