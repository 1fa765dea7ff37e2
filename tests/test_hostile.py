"""Hostile and careless traffic against a real daemon, from plain Zenoh clients on loopback.

Each test feeds a daemon (default settings unless said) a synthetic suit of Human3.6M S5 walking
in (scaled) real time, two samples per message as a suit sends them, calibrates it, and then does
what an outsider or a careless client would: junk on a dead suit's keys, forged time stamps,
discovery and calibration queries, a suit at the wrong rate, tens of thousands of device names,
keys without a segment, a second daemon. What must hold: ``ok`` only while every sensor is fresh,
the calibration survives what is not the wearer's, every message is counted exactly once, and no
traceback reaches the log. The freshness property test is at the end.
"""

import json
import logging
import math
import random
import threading
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import zenoh

from aepm.model import AEPM
from aepm.weights import default_weights, load_model
from imu_pose.noise import NOISE_PROFILES
from imu_pose.presets import PRESETS
from imu_pose.synthetic import synthesize
from service.daemon import Daemon
from service.loopback import LoopbackDaemon, free_endpoint
from service.replay import ReplayMessage, replay_messages
from service.scenario import walk_suit
from service.settings import load_settings
from service.traffic import messages_accounted

BLOCK = zenoh.CongestionControl.BLOCK
PROTOCOL_SPEED = 4.0  # the calibration protocol at 4x real time, to save the suite's time
SETTLE_S = 1.5  # sensor time of walking after the protocol, in real time, before a test's action
# A silent suit is told as no_input after input_timeout_s (0.3 s), at the worker's next pass (0.1 s
# at most), plus the transport: within this much wall time of its last message.
TOLD_WITHIN_S = 0.5
# A test loop that runs later than this behind its schedule was held back by the machine (the
# daemon shares the process with it): time bounds are not judged there.
STARVED_S = 0.1


@pytest.fixture(scope="module")
def suit(data_root):
    recording, suit = walk_suit(data_root / "h36m/S5/walking_1.txt.xz", 1000)
    messages = [m for m in replay_messages("k1", suit, recording, 2) if "/imu/" in m.key]
    return {"recording": recording, "suit": suit, "messages": messages, "start_s": suit.motion_start_s,
            "model": load_model(default_weights("full"))}  # fmt: skip


class Bench(LoopbackDaemon):
    """A daemon in this process with a client session beside it that publishes and listens
    (``received``: the estimates with their arrival), in the ways of this file's tests; device
    ``k1`` unless named."""

    def __init__(self, model: AEPM, device: str = "k1", **settings: object) -> None:
        super().__init__(model, device, **settings)

    def put(self, key: str, payload: str | bytes) -> None:
        self.session.put(key, payload, congestion_control=BLOCK)

    def stream(self, messages: list[ReplayMessage], speed: float = 1.0,
               each: Callable[[ReplayMessage], None] | None = None) -> None:  # fmt: skip
        """Publish in sensor-time order at ``speed`` times real time; ``each(message)`` after every one."""
        started, first_s = time.perf_counter(), messages[0].t_s
        for message in messages:
            if (delay := started + (message.t_s - first_s) / speed - time.perf_counter()) > 0:
                time.sleep(delay)
            self.put(message.key, message.payload)
            if each is not None:
                each(message)

    def calibrate(self, messages: list[ReplayMessage], start_s: float) -> float:
        """The protocol (fast), then SETTLE_S of walking in real time; returns the next sensor time."""
        self.stream([m for m in messages if m.t_s < start_s], PROTOCOL_SPEED)
        walking = [m for m in messages if start_s <= m.t_s < start_s + SETTLE_S]
        self.stream(walking)
        assert self.statuses_since(0.0).get("ok", 0) > 10, self.statuses_since(0.0)
        return start_s + SETTLE_S

    def statuses_since(self, since_s: float) -> Counter[str]:
        return Counter(e.status for at, e in list(self.received) if at >= since_s)

    def counters(self) -> dict[str, int]:
        """The daemon's counters once it is done: nothing queued, nothing arriving for 0.3 s."""
        deadline, last = time.monotonic() + 30, None
        while time.monotonic() < deadline:
            counters = {k: v for k, v in self.daemon.all_counters().items() if not k.startswith("published")}
            if counters == last and not counters.get("queued"):
                break
            last = counters
            time.sleep(0.3)
        return self.daemon.all_counters()


def _accounted_once(counters: dict[str, int]) -> None:
    """Every message that arrived is counted exactly once (``service.traffic``)."""
    waiting = counters.get("queued", 0) + counters.get("held_off_clock", 0)
    assert counters["received"] == messages_accounted(counters) + waiting, counters
    assert "internal_errors" not in counters


def _batch(t_s: list[float]) -> str:
    n = len(t_s)
    return json.dumps({"v": 1, "t": t_s, "gyr": [[0.0, 0.0, 0.0]] * n, "acc": [[0.0, 0.0, 9.81]] * n,
                       "mag": [[20.0, 0.0, -40.0]] * n})  # fmt: skip


def _no_input_cadence(bench: Bench, from_s: float, to_s: float) -> tuple[float, int]:
    """The delay to the first ``no_input`` after ``from_s`` (wall), and how many came until ``to_s``."""
    times = [at for at, e in list(bench.received) if from_s <= at <= to_s and e.status == "no_input"]
    return (times[0] - from_s if times else math.inf), len(times)


def test_a_dead_suit_under_junk_reads_no_input_within_the_timeout(suit, caplog):
    """The replay stops; junk goes on on the device's keys every 0.1 s (no segment, broken JSON,
    a sensor the preset does without, a forged future batch): ``no_input`` at 10 Hz all the same."""
    bench = Bench(suit["model"])
    with caplog.at_level(logging.WARNING, logger="kneestream"):
        next_s = bench.calibrate(suit["messages"], suit["start_s"])
        stopped = time.perf_counter()
        for k in range(20):  # 2 s of junk
            bench.put("kneestream/k1/imu/junk", b"junk")
            bench.put("kneestream/k1/imu/pelvis", b"{not json")
            bench.put("kneestream/k1/imu/r_shank", _batch([next_s + k / 10, next_s + k / 10 + 0.01]))
            bench.put("kneestream/k1/imu/head", _batch([next_s + 500 + k / 10, next_s + 500 + k / 10 + 0.01]))
            time.sleep(0.1)
        status = bench.daemon.status("k1")
        first_s, n = _no_input_cadence(bench, stopped, stopped + 2.0)
        counters = bench.counters()
        bench.close()
    after = bench.statuses_since(stopped + 0.1)
    # within input_timeout_s (plus the worker's 0.1 s pass and the transport), then at 10 Hz
    assert first_s <= TOLD_WITHIN_S and n >= 15, (first_s, n)
    assert after.get("ok", 0) == 0 and status["state"] == "no_input"
    _accounted_once(counters)
    assert counters["rejected_unknown_segment"] == 20 and counters["rejected_not_json"] == 20
    assert counters["ignored_unused_segment"] == 20 and counters["rejected_future"] >= 1
    assert not any(r.exc_info for r in caplog.records)


def test_legs4_whose_leg_sensors_stop_reads_no_input_while_the_arms_go_on(suit):
    bench = Bench(load_model(default_weights("legs4")), sensors="legs4")
    next_s = bench.calibrate(suit["messages"], suit["start_s"])
    legs = PRESETS["legs4"].segments
    arms_only = [m for m in suit["messages"] if next_s <= m.t_s < next_s + 1.5
                 and m.key.rsplit("/", 1)[1] not in legs]  # fmt: skip
    stopped = time.perf_counter()
    bench.stream(arms_only)
    status = bench.daemon.status("k1")
    first_s, n = _no_input_cadence(bench, stopped, stopped + 1.5)
    counters = bench.counters()
    bench.close()
    assert first_s <= TOLD_WITHIN_S and n >= 10 and status["state"] == "no_input"
    assert bench.statuses_since(stopped + 0.1).get("ok", 0) == 0
    assert counters["ignored_unused_segment"] >= len(arms_only)
    _accounted_once(counters)


def test_forged_time_stamps_never_discard_a_running_calibration(suit):
    """Beside the walking wearer: one batch on each of six sensors 100 s ahead with two samples a
    second apart; a dense burst of 1 s of plausible samples on seven sensors; and a forged clock on
    seven sensors streamed for a second of wall time. None restarts the clock."""
    bench = Bench(suit["model"])
    next_s = bench.calibrate(suit["messages"], suit["start_s"])
    others = [s for s in PRESETS["full"].segments if s != "r_thigh"]
    for segment in others[:6]:
        bench.put(f"kneestream/k1/imu/{segment}", _batch([next_s + 100.0, next_s + 101.0]))
    for segment in others[:7]:
        for k in range(50):  # 1 s of 100 Hz, all at once
            bench.put(f"kneestream/k1/imu/{segment}", _batch([next_s + 200 + (2 * k + j) / 100 for j in range(2)]))
    forging = set(others[:7])

    def forge(message: ReplayMessage) -> None:  # the suit's own batches, 300 s ahead, streamed alongside
        if message.key.rsplit("/", 1)[1] in forging:
            body = json.loads(message.payload)
            body["t"] = [t + 300.0 for t in body["t"]]
            bench.put(message.key, json.dumps(body))

    injected = time.perf_counter()
    bench.stream([m for m in suit["messages"] if next_s <= m.t_s < next_s + 1.0], each=forge)
    bench.stream([m for m in suit["messages"] if next_s + 1.0 <= m.t_s < next_s + 2.5])
    counters = bench.counters()
    bench.close()
    after = bench.statuses_since(injected)
    assert counters.get("clock_restarts", 0) == 0 and counters["clock_restarts_refused"] >= 1
    assert after.get("calibrating", 0) == 0 and after["ok"] > 50, after
    _accounted_once(counters)


def test_queries_read_status_and_only_an_explicit_request_recalibrates(suit):
    # a limit longer than the test: every request after the one accepted is refused, however
    # slowly a loaded machine sends them
    bench = Bench(suit["model"], calibrate_min_interval_s=120.0)
    next_s = bench.calibrate(suit["messages"], suit["start_s"])
    discovery = list(bench.session.get("kneestream/k1/**", timeout=2.0))
    answered = sorted(str(r.ok.key_expr) for r in discovery if r.ok is not None)
    wildcard = [
        json.loads(r.ok.payload.to_bytes()) for r in bench.session.get("kneestream/*/status", timeout=2.0) if r.ok
    ]
    bare = [r for r in bench.session.get("kneestream/k1/calibrate", timeout=2.0)]
    bench.stream([m for m in suit["messages"] if next_s <= m.t_s < next_s + 0.5])
    still = bench.daemon.status("k1")
    asked = [r for r in bench.session.get("kneestream/k1/calibrate?request=calibrate", timeout=2.0)]
    request = json.dumps({"v": 1, "request": "calibrate"})
    again = list(bench.session.get("kneestream/k1/calibrate", payload=request, timeout=2.0))
    flood_from = time.perf_counter()
    flood_requests = 2000

    def flood() -> None:  # 1,000 explicit requests a second for 2 s (or as fast as the machine allows)
        for k in range(flood_requests):
            bench.session.get("kneestream/k1/calibrate?request=calibrate", handler=lambda reply: None)
            time.sleep(max(0.0, flood_from + (k + 1) / 1000 - time.perf_counter()))

    flooder = threading.Thread(target=flood)
    flooder.start()
    bench.stream([m for m in suit["messages"] if next_s + 0.5 <= m.t_s < next_s + 2.5])
    flooder.join()
    deadline = time.monotonic() + 10.0  # the last queries' answers
    while (bench.daemon.status("k1")["counters"].get("calibrate_refused_rate_limited", 0) < flood_requests + 1
           and time.monotonic() < deadline):  # fmt: skip
        time.sleep(0.05)
    counters = bench.counters()
    status = bench.close()
    assert answered == ["kneestream/k1/status"]  # the calibrate queryable answers no discovery
    assert [s["device"] for s in wildcard] == ["k1"]
    assert bare and bare[0].err is not None and "no_request" in bare[0].err.payload.to_bytes().decode()
    assert still["state"] == "ok" and "calibrations_requested" not in still["counters"]
    assert asked[0].ok is not None and "restarting" in asked[0].ok.payload.to_bytes().decode()
    assert again[0].err is not None and "rate_limited" in again[0].err.payload.to_bytes().decode()
    assert status["counters"]["calibrations_requested"] == 1
    assert status["counters"]["calibrate_refused_rate_limited"] == flood_requests + 1  # the flood and `again`
    assert status["counters"]["calibrate_refused_no_request"] == 1
    assert status["daemon"]["counters"]["calibrate_refused_wildcard"] == 1
    # Never silent: after the one request, calibrating (and refusals: the wearer walks) at 10 Hz.
    told = [(at, e.status) for at, e in bench.received if at >= flood_from]
    gaps = np.diff([flood_from, *(at for at, _ in told)])
    worst = int(np.argmax(gaps))
    assert gaps.max() < 0.5, (gaps.max(), told[max(worst - 3, 0) : worst + 2])  # the issue saw 10 s
    _accounted_once(counters)


@pytest.mark.parametrize("rate_hz", [200.0, 50.0])
def test_a_suit_at_another_rate_is_refused_with_that_reason_from_the_start(suit, rate_hz, caplog):
    wrong = synthesize(suit["recording"], PRESETS["full"].segments, imu_rate_hz=rate_hz,
                       noise=NOISE_PROFILES["mems"], seed=0)  # fmt: skip
    messages = [m for m in replay_messages("k1", wrong, suit["recording"], 2) if "/imu/" in m.key]
    bench = Bench(suit["model"])
    with caplog.at_level(logging.WARNING, logger="kneestream"):
        bench.stream([m for m in messages if m.t_s < 3.0], PROTOCOL_SPEED)
        counters = bench.counters()
        bench.close()
    assert counters["rejected_wrong_rate"] > 100 and "accepted" not in counters
    assert "rejected_calibration_refused" not in counters and not bench.received
    warnings = [json.loads(r.getMessage()) for r in caplog.records if '"event": "wrong_rate"' in r.getMessage()]
    assert warnings and all(w["imu_rate_hz"] == 100.0 for w in warnings)  # the cause, in the log
    _accounted_once(counters)


def test_samples_closer_than_the_rate_allows_are_refused_whole(suit):
    """One batch of 1,000 samples spread over 9 ms on the right thigh, mid-walk."""
    bench = Bench(suit["model"])
    next_s = bench.calibrate(suit["messages"], suit["start_s"])
    squeezed = [next_s + 0.005 + k * 9e-6 for k in range(1000)]
    injected = time.perf_counter()
    bench.put("kneestream/k1/imu/r_thigh", _batch(squeezed))
    bench.stream([m for m in suit["messages"] if next_s <= m.t_s < next_s + 1.5])
    counters = bench.counters()
    bench.close()
    assert counters["rejected_wrong_rate"] == 1
    assert bench.statuses_since(injected + 0.1)["ok"] > 50
    _accounted_once(counters)


def _rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return math.nan


RSS_BOUND_MB = 40.0  # what 50,000 device names may add to the daemon's process, at most


def test_device_names_are_bounded_and_slots_of_silent_devices_come_back(suit):
    bench = Bench(suit["model"], device="demo", devices=["*"], max_devices=4, device_release_s=1.5)
    payload = _batch([1.0])
    before_mb = _rss_mb()
    for k in range(25_000):
        bench.put(f"kneestream/{k:064d}/imu/pelvis", payload)  # valid names, beyond the slots
        bench.put(f"kneestream/{'x' * 1990}{k:010d}/imu/pelvis", payload)  # 2,000 characters: no name
    counters = bench.counters()
    grown_mb = _rss_mb() - before_mb
    # a replay's wait for its device finds the "*" daemon's token
    assert any(r.ok is not None for r in bench.session.liveliness().get("kneestream/any-new-device/alive", timeout=2.0))
    _accounted_once(counters)
    assert counters["received"] == 50_000 and counters["rejected_bad_device_name"] == 25_000
    # the valid names: a slot for the first few (released when silent, their batch off any clock)
    assert (
        sum(counters.get(k, 0) for k in ("rejected_unknown_device", "rejected_off_clock", "held_off_clock")) == 25_000
    )
    time.sleep(2.5)  # the names that took the slots fall silent: their slots come back
    freed = bench.daemon.status("real")["daemon"]["devices"]
    for name in ("a1", "a2", "a3", "a4", "real"):
        bench.put(f"kneestream/{name}/imu/pelvis", payload)
    time.sleep(0.5)
    full = bench.daemon.status("real")
    time.sleep(2.5)  # a1-a4 silent: their slots come back
    bench.put("kneestream/real/imu/pelvis", _batch([2.0]))
    time.sleep(0.5)
    later = bench.daemon.status("real")
    bench.close()
    print(f"50,000 device names: RSS +{grown_mb:.1f} MB (bound {RSS_BOUND_MB:.0f})")
    assert grown_mb < RSS_BOUND_MB, grown_mb
    assert freed == {"used": 0, "max": 4}
    assert full["daemon"]["devices"]["used"] == 4 and full["counters"] == {}  # "real" found no slot ...
    assert full["daemon"]["counters"]["rejected_unknown_device"] == counters["rejected_unknown_device"] + 1
    assert later["counters"] == {"held_off_clock": 1}  # ... and has one now, waiting for its sensors' clock


def test_keys_without_a_segment_are_counted_and_never_raise(suit, caplog):
    bench = Bench(suit["model"])
    with caplog.at_level(logging.DEBUG):
        for key in ("kneestream/k1/imu", "kneestream/**", "kneestream/k1/**", "kneestream/k1/imu/**"):
            for _ in range(50):
                bench.put(key, _batch([1.0, 1.01]))
        counters = bench.counters()
        bench.close()
    # imu/** is a key with a segment: "**", no body segment
    assert counters["received"] == 200 and counters["rejected_bad_key"] == 150
    assert counters["rejected_unknown_segment"] == 50
    _accounted_once(counters)
    assert not any(r.exc_info for r in caplog.records)


def test_two_daemons_for_one_device_see_each_other_and_say_so(suit, caplog):
    first = Bench(suit["model"], device="dup")
    endpoint = free_endpoint()
    with caplog.at_level(logging.WARNING, logger="kneestream"):
        second = Daemon(load_settings(device="dup", listen=[endpoint], connect=[first.daemon.settings.listen[0]]),
                        suit["model"])  # fmt: skip
        time.sleep(1.5)
        one, two = first.daemon.status("dup"), second.status("dup")
        second.close()
        time.sleep(1.0)
        gone = first.daemon.status("dup")
        first.close()
    assert one["daemon"]["other_daemons"] == [second.zid] and two["daemon"]["other_daemons"] == [first.daemon.zid]
    assert "warning" in one and "warning" in two and not gone["daemon"]["other_daemons"]
    assert any("duplicate_daemon" in r.getMessage() for r in caplog.records)


@pytest.mark.parametrize("seed", [28, 29, 30])
def test_ok_means_fresh_under_arbitrary_traffic(suit, seed):
    """The property: whatever interleaving of valid, invalid, ignored and absent traffic, an
    estimate is ``ok`` only if every sensor had a batch accepted within ``input_timeout_s`` before
    it, and a suit that has sent nothing valid for longer than that is told as ``no_input`` within
    ``input_timeout_s`` (plus the transport), at 10 Hz, until it sends again. Each sensor goes
    silent and back at random; junk of every kind comes at random."""
    rng = random.Random(seed)
    bench = Bench(load_model(default_weights("legs4")), sensors="legs4")
    next_s = bench.calibrate(suit["messages"], suit["start_s"])
    legs = PRESETS["legs4"].segments
    sent: dict[str, list[float]] = {s: [] for s in legs}  # wall time of each valid batch per sensor
    walking = [m for m in suit["messages"] if next_s <= m.t_s < next_s + 12.0]
    silent_until: dict[str, float] = dict.fromkeys(legs, -1.0)
    all_silent_until = [-1.0]
    n_sent = Counter()

    def junk(message: ReplayMessage) -> None:
        kind = rng.randrange(6)
        segment = rng.choice(legs)
        if kind == 0:
            bench.put(f"kneestream/k1/imu/{segment}", b"[1, 2")
        elif kind == 1:
            bench.put(
                f"kneestream/k1/imu/{segment}", json.dumps({"v": 1, "t": ["1"], "gyr": [[0, 0, 0]], "acc": [[0, 0, 9]]})
            )
        elif kind == 2:
            bench.put("kneestream/k1/imu/l_forearm", message.payload)  # a sensor legs4 does without
        elif kind == 3:
            bench.put("kneestream/k1/imu", message.payload)
        n_sent["junk"] += 1

    silences = sorted(rng.uniform(2.0, 10.0) for _ in range(2))  # when, in wall time from the start
    drawn: list[tuple[float, float]] = []  # the suit's silences as drawn, in wall time
    late: list[tuple[float, float]] = []  # (wall time, how late the loop ran): this process's own delays
    started = time.perf_counter()
    first_s = walking[0].t_s
    for message in walking:
        now = time.perf_counter()
        if (delay := started + (message.t_s - first_s) - now) > 0:
            time.sleep(delay)
            now = time.perf_counter()
        late.append((now, now - started - (message.t_s - first_s)))
        segment = message.key.rsplit("/", 1)[1]
        if segment in legs:
            if silences and now - started >= silences[0]:  # the whole suit goes silent a while
                all_silent_until[0] = now + rng.uniform(0.5, 1.2)
                drawn.append((now, all_silent_until[0]))
                silences.pop(0)
            if now > silent_until[segment] and rng.random() < 0.0015:  # one sensor drops out a while
                silent_until[segment] = now + rng.uniform(0.05, 0.8)
            if now >= all_silent_until[0] and now >= silent_until[segment]:
                bench.put(message.key, message.payload)
                sent[segment].append(time.perf_counter())
                n_sent["valid"] += 1
        else:
            bench.put(message.key, message.payload)  # upper-body sensors: ignored by legs4
        if rng.random() < 0.3:
            junk(message)
    ended = time.perf_counter()
    time.sleep(0.8)
    counters = bench.counters()
    bench.close()
    _accounted_once(counters)
    timeout_s, transport_s = 0.3, 0.15  # transport: Zenoh, and the worker's pass
    received = list(bench.received)
    ok = [(at, e) for at, e in received if e.status == "ok" and at >= started + timeout_s + transport_s]
    assert len(ok) > 50
    for at, estimate in ok:  # fresh: every sensor accepted within the timeout before it
        for segment in legs:
            last = max((s for s in sent[segment] if s <= at), default=-math.inf)
            assert at - last <= timeout_s + transport_s, (segment, at - last, estimate)
    every_valid = sorted(s for times in sent.values() for s in times)
    gaps = [(a, b) for a, b in zip(every_valid, [*every_valid[1:], ended], strict=True) if b - a > timeout_s + 0.3]
    assert gaps, "no silence of the whole suit was drawn"
    # The daemon runs in this process: where the machine held the process back (the loop itself ran
    # late, as beside a training run on every core), a silence is the machine's, not the suit's, and
    # the time it is told in says nothing of the daemon. Those are left out, and counted.
    checked = 0
    for a, b in gaps:  # a silence of the suit: no_input from input_timeout_s on, at 10 Hz
        was_drawn = any(start - 0.1 <= b and a <= end for start, end in drawn)
        if not was_drawn or max((d for at, d in late if a < at <= b), default=0.0) > STARVED_S:
            continue
        told = [at for at, e in received if a < at <= b and e.status == "no_input"]
        assert told and told[0] - a <= TOLD_WITHIN_S, (a, b, told[:3])
        assert len(told) >= int((b - a - timeout_s - 0.15) * 10) - 1, (b - a, len(told))
        checked += 1
    if not checked:
        pytest.skip(f"this process was held back by more than {STARVED_S} s in every drawn silence")
    print(
        f"property: {n_sent['valid']} valid and {n_sent['junk']} junk messages, {len(gaps)} silences, "
        f"{sum(len(v) < 2 for v in sent.values())} sensors never heard, {len(ok)} ok estimates checked, "
        f"{checked} of {len(gaps)} silences timed"
    )
