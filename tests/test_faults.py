"""Faults around a running daemon, over real Zenoh sessions: the replay killed and restarted, the
daemon killed and restarted, the router restarted under a client-mode daemon. In each the
estimates' status says what happens, nothing stale is published as ``ok``, and the service
recovers by itself within the time stated here and in ``docs/wire-format.md``.

One 20 s stretch of Human3.6M S5 walking (a synthetic suit) is cut at 8 s of motion.
"""

import json
import time
from dataclasses import replace

import numpy as np
import pytest

from aepm.weights import default_weights, load_model
from service.loopback import AS_FAST_AS_POSSIBLE, LoopbackDaemon, free_endpoint
from service.messages import KneeEstimate
from service.pipeline import DevicePipeline
from service.replay import replay_messages, retimed
from service.scenario import walk_suit
from service.traffic import messages_accounted
from service.zenoh_session import open_session
from tests.helpers import window_fill_s

CUT_S = 8.0  # motion time at which the faults happen
FAST = {**AS_FAST_AS_POSSIBLE, "input_timeout_s": 0.3}


@pytest.fixture(scope="module")
def walk(data_root):
    recording, suit = walk_suit(data_root / "h36m/S5/walking_1.txt.xz", 1000)
    replayed = replay_messages("fault", suit, recording, 5)
    messages = [m for m in replayed if "/imu/" in m.key]
    truths = [json.loads(m.payload) for m in replayed if "/truth/" in m.key]
    truth_deg = {round(t["t"] * 50): t["angle_deg"] for t in truths}  # by 50 Hz frame
    cut_s = suit.motion_start_s + CUT_S
    return {"model": load_model(default_weights("full")), "messages": messages, "cut_s": cut_s,
            "suit": suit, "truth_deg": truth_deg}  # fmt: skip


def _bench(model, **settings) -> LoopbackDaemon:
    return LoopbackDaemon(model, "fault", **{**FAST, **settings})


def _clean(walk) -> list[KneeEstimate]:
    bench = _bench(walk["model"], input_timeout_s=30.0)
    bench.send(walk["messages"])
    bench.close()
    return [e for e in bench.estimates if e.status != "calibrating"]


@pytest.fixture(scope="module")
def clean(walk):
    return _clean(walk)


def _first_ok_after(estimates: list[KneeEstimate], t_s: float) -> float:
    return next(e.t for e in estimates if e.t >= t_s and e.status == "ok") - t_s


def test_a_restarted_replay_moves_the_clock_and_recalibrates(walk, clean):
    """Killed at 8 s of motion, silent a while, restarted from its beginning (time 0 again)."""
    before = [m for m in walk["messages"] if m.t_s < walk["cut_s"]]
    bench = _bench(walk["model"])
    bench.send(before)
    time.sleep(0.6)  # silence: the daemon says no_input
    n_before = len(bench.estimates)
    # A restarted suit streams in time: the new clock must hold for RESTART_SPAN_S of wall time.
    bench.send(walk["messages"], speed=8.0)
    status = bench.close()
    quiet = [e for e in bench.estimates[:n_before] if e.status == "no_input"]
    # (no_input: the heartbeat, on until the restarted stream is accepted)
    again = [e for e in bench.estimates[n_before:] if e.status != "no_input"]
    assert quiet and all(e.var_deg2 >= 1e4 for e in quiet)
    assert status["counters"]["clock_restarts"] == 1
    assert again[0].status == "calibrating"  # a new protocol on the new clock
    # (no_input where this process's replay paused for over 0.3 s: the GIL)
    estimating = [e for e in again if e.status not in ("calibrating", "no_input")]
    # The new clock's stream is the clean run's, from its first sample: the same estimates.
    assert [e.t for e in estimating] == [e.t for e in clean]
    assert np.abs(np.array([e.angle_deg for e in estimating]) - [e.angle_deg for e in clean]).max() < 1e-4


def test_a_restarted_daemon_resumes_on_the_kept_calibration(walk, clean, tmp_path):
    before = [m for m in walk["messages"] if m.t_s < walk["cut_s"]]
    after = [m for m in walk["messages"] if m.t_s >= walk["cut_s"]]
    first = _bench(walk["model"], state_dir=tmp_path)
    first.send(before)
    first.close()  # as good as killed: the calibration was kept when it was made
    assert (tmp_path / "fault.calibration.json").is_file()
    second = _bench(walk["model"], state_dir=tmp_path)
    second.send(after)
    status = second.close()
    assert status["counters"]["calibrations_resumed"] == 1
    assert not any(k.startswith("rejected") or k == "internal_errors" for k in status["counters"])
    resumed = second.estimates
    assert all(e.status != "calibrating" for e in resumed)
    start_s = after[0].t_s
    # Recovery: the filters converge (0.8 s), then AEPM's window fills (0.5 s).
    assert _first_ok_after(resumed, start_s) <= 1.4
    # Its orientation filters start afresh mid-walk, so its angles differ from the clean run's
    # until they converge (tau_acc 3 s, tau_mag 18 s): the claim is accuracy, not equality.
    # Measured: 6.82 deg against the clean run's 6.10 from 3 s on; the difference between the two
    # runs about 4 deg RMS over 3-7 s and 2 over 7-12 s.
    reference = {round(e.t * 50): e.angle_deg for e in clean}
    settled = np.array([(e.t - start_s, e.angle_deg, reference[round(e.t * 50)], walk["truth_deg"][round(e.t * 50)])
                        for e in resumed if e.t > start_s + 3.0 and e.status == "ok"])  # fmt: skip
    assert len(settled) > 200
    elapsed_s, resumed_deg, clean_deg, truth_deg = settled.T

    def rms(x: np.ndarray) -> float:
        return float(np.sqrt(np.mean(x**2)))

    assert rms(resumed_deg - truth_deg) < rms(clean_deg - truth_deg) + 1.0  # as the stand-walk bound
    # and its filters converge towards the clean run's: the later half nearer than the earlier
    later = elapsed_s > np.median(elapsed_s)
    assert rms((resumed_deg - clean_deg)[later]) < rms((resumed_deg - clean_deg)[~later])


def test_a_defect_leaves_the_worker_serving(walk, clean, monkeypatch):
    """An exception no input should cause (a defect, injected here in one frame) must not stop the
    worker, which alone serves every device: counted, logged, and the frame made at the next message."""
    made = original = DevicePipeline._frame

    def defective(self, index, received_s):
        nonlocal made
        if made is original and index > 400:  # once, 8 s of frames after the protocol began
            made = None
            raise RuntimeError("an injected defect")
        return original(self, index, received_s)

    monkeypatch.setattr(DevicePipeline, "_frame", defective)
    bench = _bench(walk["model"], input_timeout_s=30.0)
    bench.send(walk["messages"])
    status = bench.close()
    assert made is None and status["counters"]["internal_errors"] == 1
    served = [e for e in bench.estimates if e.status != "calibrating"]
    assert [e.t for e in served] == [e.t for e in clean]
    np.testing.assert_allclose([e.angle_deg for e in served], [e.angle_deg for e in clean], atol=1e-3)


def test_a_restarted_daemon_without_a_kept_calibration_never_says_ok(walk):
    """Mid-walk there is no still pose to calibrate on: it says so, and publishes no angle as ok."""
    after = [m for m in walk["messages"] if m.t_s >= walk["cut_s"]]
    bench = _bench(walk["model"])
    bench.send(after)
    status = bench.close()
    assert status["counters"]["rejected_calibration_refused"] >= 1
    # a refusal among the batches the clock agreement hands on at once is no defect: the rest of
    # them belong to the refused calibration, and every message is told of once
    assert "internal_errors" not in status["counters"] and "internal_errors" not in status["daemon"]["counters"]
    assert messages_accounted(status["counters"]) == len([m for m in after if "/imu/" in m.key])
    # calibrating while it sends, and no_input once it has gone quiet (the heartbeat): never an angle
    assert {e.status for e in bench.estimates} == {"calibrating", "no_input"}


def test_a_hub_restarted_mid_walk_is_refused_a_calibration_without_a_defect(walk):
    """The hub restarts while the wearer walks: its clock starts from 0 again, on motion. The
    sensors agree on the new clock and hand on half a second of batches at once; the calibration
    on them is refused (no still pose), and the batches after the refused one belong to it: no
    defect, every message told of once, and never an angle as ok on the new clock."""
    cut_s = walk["cut_s"]
    before = [m for m in walk["messages"] if m.t_s < cut_s]

    def from_zero(message):  # the restarted hub's clock: the walk's time less cut_s
        body = json.loads(message.payload)
        body["t"] = [t - cut_s for t in body["t"]]
        return replace(message, t_s=message.t_s - cut_s, payload=json.dumps(body))

    after = [from_zero(m) for m in walk["messages"] if m.t_s >= cut_s and "/imu/" in m.key]
    bench = _bench(walk["model"])
    bench.send(before)
    time.sleep(0.6)  # the old clock's sensors fall silent, as a hub's do when it restarts
    n_before = len(bench.estimates)
    bench.send(after, speed=8.0)  # in time: the new clock must hold for RESTART_SPAN_S of wall time
    status = bench.close()
    counters = status["counters"]
    assert counters["clock_restarts"] == 1 and counters["rejected_calibration_refused"] >= 1
    assert "internal_errors" not in counters and "internal_errors" not in status["daemon"]["counters"]
    assert messages_accounted(counters) == len([m for m in before + after if "/imu/" in m.key])
    assert "ok" not in {e.status for e in bench.estimates[n_before:]}


def test_a_restarted_router_loses_the_outage_only(walk, clean):
    """Daemon and sensors are clients of a router, which restarts: 2 s of samples are lost."""
    endpoint = free_endpoint()
    router = open_session("router", [endpoint], [])
    bench = _bench(walk["model"], mode="client", endpoint=endpoint)
    bench.send([m for m in walk["messages"] if m.t_s < walk["cut_s"]])
    router.close()
    time.sleep(1.0)
    router = open_session("router", [endpoint], [])
    assert bench.wait_reachable()  # the clients reconnect
    time.sleep(0.5)  # and declare their subscriptions again
    resume_s = walk["cut_s"] + 2.0
    bench.send([m for m in walk["messages"] if m.t_s >= resume_s])
    status = bench.close()
    router.close()
    assert status["frames_skipped"] > 0  # the outage is not published after the fact
    after = [e for e in bench.estimates if e.t >= resume_s and e.status != "no_input"]
    assert after and _first_ok_after(after, resume_s) <= window_fill_s(walk["model"]) + 0.1  # AEPM's window fills again
    assert all(e.status != "ok" for e in bench.estimates if walk["cut_s"] + 0.2 < e.t < resume_s)
    reference = {round(e.t * 50): e.angle_deg for e in clean}
    late = [e.angle_deg - reference[round(e.t * 50)] for e in after if e.t > resume_s + 2.0 and e.status == "ok"]
    assert len(late) > 100 and np.sqrt(np.mean(np.square(late))) < 3.0


@pytest.mark.parametrize("jump_s", [0.5, -0.5, 3.0])
def test_a_sensor_clock_that_jumps_is_put_back(walk, clean, jump_s):
    """The left forearm's clock jumps at 8 s of motion: its batches are refused (ahead, or out of
    order) and the device is degraded until its offset has held for 0.5 s; then it is corrected."""
    cut_s = walk["cut_s"]
    bench = _bench(walk["model"])
    bench.send(retimed(walk["messages"], "l_forearm", cut_s, lambda t: t + jump_s))
    status = bench.close()
    assert status["counters"]["clock_corrections"] == 1 and "clock_restarts" not in status["counters"]
    estimates = [e for e in bench.estimates if e.status != "no_input"]
    assert all(e.status != "ok" for e in estimates if cut_s + 0.05 < e.t < cut_s + 0.5)
    assert _first_ok_after(estimates, cut_s) <= 0.5 + 0.1 + window_fill_s(walk["model"]) + 0.1  # held, then a window
    reference = {round(e.t * 50): e.angle_deg for e in clean}
    late = [e.angle_deg - reference[round(e.t * 50)] for e in estimates if e.t > cut_s + 3.0 and e.status == "ok"]
    assert len(late) > 300 and np.sqrt(np.mean(np.square(late))) < 1.0


def test_a_sensor_clock_that_runs_fast_is_put_back_in_steps(walk, clean):
    """Its clock gains 3 % from 8 s of motion on (0.36 s over the remaining 12 s)."""
    cut_s = walk["cut_s"]
    bench = _bench(walk["model"])
    bench.send(retimed(walk["messages"], "l_forearm", cut_s, lambda t: cut_s + (t - cut_s) * 1.03))
    status = bench.close()
    assert status["counters"]["clock_corrections"] >= 1
    estimates = [e for e in bench.estimates if e.status != "no_input"]
    last = estimates[-50:]
    assert {e.status for e in last} == {"ok"}  # on the others' clock again at the end
    reference = {round(e.t * 50): e.angle_deg for e in clean}
    late = [e.angle_deg - reference[round(e.t * 50)] for e in estimates if e.t > cut_s and e.status == "ok"]
    assert np.sqrt(np.mean(np.square(late))) < 3.0


def test_most_sensors_silent_leave_the_rest_on_the_clock(walk, clean):
    """Eight of twelve sensors stop for 5 s: the other four are not "ahead" of them, no clock moves,
    and AEPM is back a window after their return."""
    upper = ("sternum", "head", "l_shoulder", "r_shoulder", "l_upper_arm", "r_upper_arm", "l_forearm", "r_forearm")
    cut_s = walk["cut_s"]
    kept = [m for m in walk["messages"] if not (m.key.rsplit("/", 1)[1] in upper and cut_s <= m.t_s < cut_s + 5.0)]
    bench = _bench(walk["model"])
    bench.send(kept)
    status = bench.close()
    rejected = [k for k in status["counters"] if k.startswith("rejected_") or k == "clock_restarts"]
    assert rejected == []
    estimates = [e for e in bench.estimates if e.status != "calibrating"]
    silent = [e for e in estimates if cut_s + 0.05 < e.t < cut_s + 5.0]
    assert len(silent) > 200 and {e.status for e in silent} == {"no_input"}  # AEPM alone here: none
    assert _first_ok_after(estimates, cut_s + 5.0) <= window_fill_s(walk["model"]) + 0.1


def test_the_sensor_back_first_after_a_silence_is_not_ahead_of_those_not_back(walk):
    """Every sensor falls silent for 1 s of motion (and over the input timeout of wall time); the
    right thigh is back first and sends two batches before any other sensor is back. The sensors
    not heard again are no reference: nothing is refused as "ahead", no clock moves."""
    cut_s = walk["cut_s"]
    before = [m for m in walk["messages"] if m.t_s < cut_s]
    after = [m for m in walk["messages"] if m.t_s >= cut_s + 1.0]
    thigh_first = [m for m in after if m.key.endswith("/r_thigh")][:2]
    after = thigh_first + [m for m in after if m not in thigh_first]
    bench = _bench(walk["model"])
    bench.send(before)
    bench.send(after)  # send waits until the daemon has been still for 0.5 s: a silence of the device
    status = bench.close()
    moved = [k for k in status["counters"] if k.startswith(("rejected_", "clock_"))]
    assert moved == [] and status["counters"]["accepted"] == len(before) + len(after)
