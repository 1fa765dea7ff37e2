"""Session recordings end to end: a suit replayed through a live daemon that records it (as
``serve --record`` does), the file read back, summarised, re-run offline to the live estimates,
and replayed; the recorder killed mid-write; a recording that cannot be written."""

import json
import logging
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

from aepm.left_knee_bias import LeftKneeBias, bias_from_record
from aepm.weights import default_weights, load_model
from fusion.thigh_training import load_thigh
from fusion.weights import calibrations_for, default_thigh_weights
from service.cli import main
from service.loopback import AS_FAST_AS_POSSIBLE, LoopbackDaemon, free_endpoint
from service.recording.commands import recorded_imu
from service.recording.reader import Recording
from service.recording.recorder import Destination, Recorder
from service.recording.rerun import against_live, read_session, rerun
from service.recording.session_file import Rotation, SessionFile
from service.replay import replay_messages
from service.scenario import walk_suit
from service.zenoh_session import EPHEMERAL_LOOPBACK, open_session

DEVICE = "rec"


@pytest.fixture(scope="module")
def recorded(data_root, tmp_path_factory):
    """A CMU walk (with its truth) through a daemon with the thigh estimator and the variance
    calibration, recorded from the daemon's own session; beside it a recorder on a full disk."""
    folder = tmp_path_factory.mktemp("recordings")
    weights, thigh_weights = default_weights("full"), default_thigh_weights()
    model, thigh = load_model(weights), load_thigh(thigh_weights)
    _, calibrations = calibrations_for(weights, thigh_weights)
    recording, suit = walk_suit(data_root / "cmu_bvh/07_01.bvh.gz")
    messages = replay_messages(DEVICE, suit, recording, 5)
    bench = LoopbackDaemon(model, DEVICE, thigh=thigh, calibrations=calibrations, **AS_FAST_AS_POSSIBLE)
    recorder = Recorder(bench.daemon.session, [DEVICE], Destination(folder=folder))
    not_a_folder = folder.parent / "a_file"
    not_a_folder.write_text("")
    unwritable = Recorder(bench.daemon.session, [DEVICE], Destination(folder=not_a_folder / "sessions"))
    time.sleep(1.2)  # a status answer before the suit starts
    bench.send(messages)
    time.sleep(1.2)  # and one after its last estimate
    # the daemon goes on publishing its no_input heartbeat: what the listener had seen when the
    # recorder closed bounds what the file must hold from below, what it saw by the end from above
    seen_before_close = len(bench.estimates)
    recorder.close()
    unwritable.close()
    status = bench.close()
    (path,) = recorder.paths(DEVICE)
    return {"path": path, "messages": messages, "live": bench.estimates, "seen_before_close": seen_before_close,
            "status": status, "model": model,
            "thigh": thigh, "calibrations": calibrations, "unwritable": unwritable}  # fmt: skip


def test_a_recording_holds_every_message_on_its_channel_with_its_schema(recorded):
    file = Recording(recorded["path"])
    messages = list(file.messages())
    assert file.complete
    sent = recorded["messages"]
    imu = [m for m in messages if m.schema_name == "kneestream.ImuBatch/1"]
    assert [(m.key, m.payload.decode()) for m in imu] == [(m.key, m.payload) for m in sent if "/imu/" in m.key]
    truth = [m for m in messages if m.schema_name == "kneestream.Truth/1"]
    assert len(truth) == sum("/truth/" in m.key for m in sent)
    estimates = [m for m in messages if m.schema_name == "kneestream.KneeEstimate/1"]
    # every one the daemon published while it recorded, as a listener saw them, in order
    assert recorded["seen_before_close"] <= len(estimates) <= len(recorded["live"])
    live = [(e.t, e.status, e.angle_deg) for e in recorded["live"][: len(estimates)]]
    in_file = [json.loads(m.payload) for m in estimates]
    assert [(e["t"], e["status"], e["angle_deg"]) for e in in_file] == live
    assert {e.status for e in recorded["live"][len(estimates) :]} <= {"no_input"}  # only the heartbeat after
    events = [json.loads(m.payload)["event"] for m in messages if m.schema_name == "kneestream.CalibrationEvent/1"]
    assert events == ["started", "calibrated"]
    statuses = [json.loads(m.payload) for m in messages if m.schema_name == "kneestream.Status/1"]
    assert len(statuses) >= 2 and statuses[-1]["counters"]["accepted"] == len(imu)
    assert all(m.key.startswith(f"kneestream/{DEVICE}/") for m in messages)
    # publish time: the message's own sensor time
    last = json.loads(imu[-1].payload)["t"][-1]
    assert imu[-1].publish_time_ns == round(last * 1e9)


def test_the_recorded_input_rerun_offline_gives_the_live_estimates(recorded):
    session = read_session(recorded["path"])
    # the correction the daemon served (the shipped calibration's), from its recorded status
    bias = session.status["left_knee_bias"]
    estimates = rerun(session, "full", recorded["model"], recorded["thigh"], recorded["calibrations"],
                      left_knee_bias=bias_from_record(bias))  # fmt: skip
    live = [e for e in recorded["live"] if e.status in ("ok", "degraded")]
    compared = against_live(estimates, live)
    assert compared["compared"] == len(live) > 100 and compared["live_without_rerun"] == 0
    assert compared["max_abs_difference_deg"] < 1e-4


def test_a_rerun_takes_the_recorded_daemons_protocol_magnetometer_and_left_knee_bias(data_root, tmp_path):
    """A daemon on the stand-walk protocol without magnetometers, with the left knee's symmetry that
    its variance calibration was fitted with: its status says so, and ``evaluate --recording``
    runs the recorded input as it did."""
    weights, thigh_weights = default_weights("full"), default_thigh_weights()
    _, calibrations = calibrations_for(weights, thigh_weights)
    fitted_with_symmetry = replace(calibrations, left_knee_bias=LeftKneeBias("symmetry", 2.0))
    recording, suit = walk_suit(data_root / "cmu_bvh/07_01.bvh.gz", protocol="stand-walk")
    bench = LoopbackDaemon(load_model(weights), DEVICE, thigh=load_thigh(thigh_weights),
                           calibrations=fitted_with_symmetry, calibration_protocol="stand-walk", use_mag=False,
                           **AS_FAST_AS_POSSIBLE)  # fmt: skip
    recorder = Recorder(bench.daemon.session, [DEVICE], Destination(folder=tmp_path))
    time.sleep(1.2)  # a status answer before the suit starts
    bench.send(replay_messages(DEVICE, suit, recording, 5))
    recorder.close()
    status = bench.close()
    assert status["calibration_protocol"] == "stand-walk"
    assert bias_from_record(status["left_knee_bias"]) == LeftKneeBias("symmetry", 2.0) and status["use_mag"] is False
    live = [e for e in bench.estimates if e.status in ("ok", "degraded")]
    report = tmp_path / "rerun.json"
    assert main(["evaluate", "--recording", str(recorder.paths(DEVICE)[0]), "--report", str(report)]) == 0
    against = json.loads(report.read_text())["against_live"]
    assert against["compared"] == len(live) > 40 and against["max_abs_difference_deg"] < 1e-4


def test_evaluate_and_inspect_read_a_recording(recorded, tmp_path, capsys):
    report = tmp_path / "rerun.json"
    assert main(["evaluate", "--recording", str(recorded["path"]), "--report", str(report)]) == 0
    result = json.loads(report.read_text())
    assert result["thigh"] and result["variance_calibrated"]  # as the recorded daemon ran
    assert result["against_live"]["max_abs_difference_deg"] < 1e-4
    assert result["truth"]["scored"] > 100 and result["truth"]["rmse_deg"] < 20.0
    capsys.readouterr()
    assert main(["inspect", str(recorded["path"]), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    channels = summary["channels"]
    assert summary["complete"] and len(channels) == 12 + 4  # 12 sensors, estimate, truth, status, calibration
    assert channels[f"kneestream/{DEVICE}/imu/pelvis"]["schema"] == "kneestream.ImuBatch/1"
    assert channels[f"kneestream/{DEVICE}/imu/pelvis"]["messages"] == sum(
        m.key.endswith("/imu/pelvis") for m in recorded["messages"]
    )


def test_a_replay_of_a_recording_sends_its_batches_with_their_recorded_timing(recorded):
    again = recorded_imu(recorded["path"], "other")
    imu = [m for m in again if "/imu/" in m.key]
    sent = [m for m in recorded["messages"] if "/imu/" in m.key]
    assert [m.payload.decode() for m in imu] == [m.payload for m in sent]
    assert all(m.key.startswith("kneestream/other/") for m in again)
    arrivals = [m.log_time_ns for m in Recording(recorded["path"]).messages() if "/imu/" in m.key]
    assert [m.t_s for m in imu] == [(t - arrivals[0]) / 1e9 for t in arrivals]


def test_a_recording_that_cannot_be_written_is_one_line_and_the_daemon_serves_on(recorded, caplog):
    # serve --record into a folder that cannot be made: told, and every estimate published all the same
    assert list(recorded["unwritable"].failed) == ["*"] and recorded["unwritable"].counters["recorded"] == 0
    assert len(recorded["live"]) > 100 and recorded["status"]["counters"].get("internal_errors", 0) == 0
    with caplog.at_level(logging.ERROR, logger="kneestream.record"):
        session = open_session("peer", [EPHEMERAL_LOOPBACK], [])
        disk_full = Recorder(session, ["full"], Destination(out=Path("/dev/full")))  # every write: ENOSPC
        for k in range(50):
            session.put("kneestream/full/knee/estimate", json.dumps({"v": 1, "t": k / 50}))
        time.sleep(1.5)  # a flush
        disk_full.close()
        session.close()
    assert "No space left" in disk_full.failed["full"]
    lines = [r.getMessage() for r in caplog.records if "recording_failed" in r.getMessage()]
    assert len(lines) == 1 and "\n" not in lines[0]


def test_files_rotate_by_size_and_every_part_reads_back(tmp_path):
    file = SessionFile(tmp_path / "s.mcap", Rotation(max_bytes=20_000))
    for k in range(3000):
        file.write("kneestream/d/knee/estimate", json.dumps({"v": 1, "t": k / 50, "angle_deg": k % 60}).encode(),
                   time.time_ns())  # fmt: skip
        if k % 100 == 99:
            file.flush()
    file.close()
    assert len(file.paths) > 2 and file.paths[1].name == "s-0001.mcap"
    parts = [list(Recording(p).messages()) for p in file.paths]
    assert sum(len(p) for p in parts) == 3000
    assert [json.loads(m.payload)["t"] for p in parts for m in p] == [k / 50 for k in range(3000)]


def test_a_recorder_killed_mid_write_loses_at_most_the_last_second(tmp_path):
    endpoint = free_endpoint()
    session = open_session("peer", [endpoint], [])
    out = tmp_path / "killed.mcap"
    record = subprocess.Popen([sys.executable, "-m", "service.cli", "record", "--device", "k", "--out", str(out),
                               "--connect", endpoint], stderr=subprocess.PIPE, text=True)  # fmt: skip
    sent: list[tuple[float, int]] = []  # (when, number)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not out.exists():
            session.put("kneestream/k/knee/estimate", json.dumps({"v": 1, "t": 0.0, "n": -1}))
            time.sleep(0.05)
        assert out.exists(), record.stderr.read() if record.poll() is not None else "no file"
        started = time.monotonic()
        while time.monotonic() - started < 3.0:
            session.put("kneestream/k/knee/estimate", json.dumps({"v": 1, "t": len(sent) / 100, "n": len(sent)}))
            sent.append((time.monotonic(), len(sent)))
            time.sleep(0.01)
        killed_at = time.monotonic()
        record.send_signal(signal.SIGKILL)
        record.wait(timeout=10)
    finally:
        if record.poll() is None:
            record.kill()
        session.close()
    file = Recording(out)
    numbers = {json.loads(m.payload)["n"] for m in file.messages()}
    assert not file.complete  # killed: no summary, no footer
    assert {n for at, n in sent if at < killed_at - 1.0} <= numbers
