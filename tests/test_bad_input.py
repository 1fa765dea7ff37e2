"""A flood of bad messages through a real daemon: counted by reason, and nothing of the good lost.

One daemon serves two devices on loopback. Device ``clean`` gets a replayed suit; device
``flood`` gets the same suit with 10,000 malformed or implausible messages interleaved (every kind
of DESIGN.md's validation, plus messages for a device nobody serves). The estimates of both must
be the same, and every bad message counted under its reason.
"""

import json
import random
import time
from collections import Counter

import numpy as np
import pytest
import zenoh

from aepm.weights import default_weights, load_model
from imu_pose.presets import PRESETS
from service.daemon import Daemon
from service.messages import ImuBatch, KneeEstimate
from service.replay import ReplayMessage, replay_messages
from service.scenario import walk_suit
from service.sensor_clock import SensorClockWatch
from service.settings import load_settings
from service.zenoh_session import EPHEMERAL_LOOPBACK, open_session
from tests.test_service import _free_port

N_BAD = 10_000


def _bad_message(kind: int, sent: list[ReplayMessage], rng: random.Random) -> tuple[str, bytes | str, str]:
    """(key after the device, payload, expected reason) of bad message kind ``kind`` (any int),
    made from the good messages ``sent`` so far."""

    def batch(**changes) -> str:
        message = json.loads(rng.choice(sent).payload)
        message.update(changes)
        return json.dumps(message)

    def duplicate() -> tuple[str, str, str]:  # a message already sent: not after its sensor's newest
        message = rng.choice(sent[: len(sent) - 24])
        return "imu/" + message.key.rsplit("/", 1)[1], message.payload, "out_of_order"

    kinds = [
        lambda: ("imu/pelvis", b"{not json" + bytes([rng.randrange(256)]), "not_json"),
        lambda: ("imu/pelvis", batch(v=2), "invalid"),
        lambda: ("imu/head", batch(t="soon"), "invalid"),
        lambda: ("imu/sternum", batch(gyr=[[0.0, 0.0]] * 5), "invalid"),
        lambda: ("imu/r_thigh", batch(acc=[[0.0, 0.0, 9.8]] * 2), "invalid"),
        lambda: ("imu/l_thigh", batch(gyr=[[float("nan"), 0.0, 0.0]] * 5), "not_finite"),
        lambda: ("imu/l_shank", batch(acc=[[float("inf"), 0.0, 0.0]] * 5), "not_finite"),
        lambda: ("imu/r_forearm", batch(gyr=[[80.0, 0.0, 0.0]] * 5), "implausible"),
        lambda: ("imu/l_forearm", batch(acc=[[0.0, 0.0, 500.0]] * 5), "implausible"),
        lambda: ("imu/tail", batch(), "unknown_segment"),
        lambda: ("imu/pelvis/extra", batch(), "unknown_segment"),
        lambda: ("imu/pelvis", batch(t=[0.3, 0.2, 0.1, 0.0, -0.1]), "time_not_increasing"),
        duplicate,
        lambda: ("imu/head", batch(t=[1.0e6 + k / 100 for k in range(5)]), "future"),
        lambda: ("imu/r_upper_arm", b"{" + b" " * 300_000 + b"}", "oversized"),
        lambda: ("imu/pelvis", batch(t=[], gyr=[], acc=[], mag=[]), "too_many_samples"),
    ]
    return kinds[kind % len(kinds)]()


@pytest.fixture(scope="module")
def flooded(data_root):
    recording, suit = walk_suit(data_root / "h36m/S5/walking_1.txt.xz", 400)
    good = {device: [m for m in replay_messages(device, suit, recording, 5) if "/imu/" in m.key]
            for device in ("clean", "flood")}  # fmt: skip
    rng = random.Random(0)
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    # This replay runs as fast as it can: its pauses are no silence, and what waits is not stale.
    settings = load_settings(devices=["clean", "flood"], listen=[endpoint], input_timeout_s=30.0,
                             max_queue_age_s=60.0)  # fmt: skip
    daemon = Daemon(settings, load_model(default_weights("full")))
    session = open_session("peer", [EPHEMERAL_LOOPBACK], [endpoint])
    lines: dict[str, list[str]] = {"clean": [], "flood": []}
    subscribers = [session.declare_subscriber(f"kneestream/{d}/knee/estimate",
                                              lambda s, d=d: lines[d].append(s.payload.to_bytes().decode()))
                   for d in lines]  # fmt: skip
    time.sleep(1.0)
    block = zenoh.CongestionControl.BLOCK
    # The clean stream first, then the flooded one: bad messages after every good one but the
    # first 100 (the clock is set by then), and a few for a device that is not served.
    for message in good["clean"]:
        session.put(message.key, message.payload, congestion_control=block)
    expected: Counter[str] = Counter()
    flood = good["flood"]
    per_good = -(-N_BAD // (len(flood) - 100))
    for index, message in enumerate(flood):
        session.put(message.key, message.payload, congestion_control=block)
        for _ in range(per_good if index >= 100 else 0):
            if expected.total() < N_BAD:
                key, payload, reason = _bad_message(expected.total(), flood[: index + 1], rng)
                session.put(f"kneestream/flood/{key}", payload, congestion_control=block)
                expected[reason] += 1
        if index % 50 == 0:
            session.put("kneestream/ghost/imu/pelvis", message.payload, congestion_control=block)
    n_good = len(good["flood"])
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and sum(daemon.status("flood")["counters"].values()) < n_good + N_BAD:
        time.sleep(0.2)
    time.sleep(1.0)
    statuses = {d: daemon.status(d) for d in ("clean", "flood", "ghost")}
    for subscriber in subscribers:
        subscriber.undeclare()
    session.close()
    daemon.close()
    return {"lines": lines, "statuses": statuses, "expected": expected, "n_good": n_good}


def _counters(status: dict) -> dict[str, int]:
    return {k: v for k, v in status["counters"].items() if not k.startswith("published")}


def test_every_bad_message_is_counted_by_reason(flooded):
    counters = _counters(flooded["statuses"]["flood"])
    rejected = {k.removeprefix("rejected_"): v for k, v in counters.items() if k.startswith("rejected_")}
    assert flooded["expected"].total() == N_BAD
    assert rejected == dict(flooded["expected"])
    assert counters["accepted"] == flooded["n_good"]
    assert _counters(flooded["statuses"]["clean"]) == {"accepted": flooded["n_good"]}
    assert flooded["statuses"]["ghost"]["counters"] == {}  # a device not served is never read


def test_the_good_stream_gives_the_same_estimates_as_without_the_flood(flooded):
    clean, flood = (
        [KneeEstimate.model_validate_json(line) for line in flooded["lines"][d]] for d in ("clean", "flood")
    )
    assert len(clean) == len(flood) > 100
    assert [e.t for e in clean] == [e.t for e in flood]
    assert [e.status for e in clean] == [e.status for e in flood]
    assert sum(e.status == "ok" for e in flood) > 100
    assert np.abs(np.array([e.angle_deg for e in clean]) - [e.angle_deg for e in flood]).max() < 1e-4
    np.testing.assert_allclose([e.var_deg2 for e in clean], [e.var_deg2 for e in flood], rtol=1e-5)


def _batch(t0_s: float, n: int = 5) -> ImuBatch:
    t = [t0_s + k / 100 for k in range(n)]
    return ImuBatch(v=1, t=t, gyr=[(0.0, 0.0, 0.0)] * n, acc=[(0.0, 0.0, 9.8)] * n)


def test_the_sensors_clock_is_the_one_most_agree_on_whatever_else_arrives():
    segments = PRESETS["legs4"].segments  # 4 sensors: 2 must agree (the third joins them)
    watch = SensorClockWatch(segments, min_span_s=0.1)
    rng = random.Random(1)
    offered, agreed = [], None
    for k in range(10):
        for segment in segments[:3]:
            assert watch.offer(segment, _batch(rng.uniform(-1e6, 1e6))) is None  # scattered stamps never agree
            offered.append((segment, _batch(20.0 + k * 0.05)))
            if (agreed := watch.offer(*offered[-1])) is not None:
                break
        if agreed is not None:
            break
    assert agreed is not None and agreed == sorted(offered, key=lambda sb: sb[1].t[-1])  # every good batch
    assert watch.n_batches == 0 and watch.discarded == k * 3 + segments[:3].index(segment) + 1  # the junk


def test_five_sensors_of_twelve_are_no_clock():
    segments = PRESETS["full"].segments
    watch = SensorClockWatch(segments, min_span_s=0.1)
    assert all(watch.offer(s, _batch(k * 0.05)) is None for k in range(40) for s in segments[:5])
    assert watch.offer(segments[5], _batch(1.95)) is None  # a sixth, but not for 0.1 s yet
    assert watch.offer(segments[5], _batch(2.05)) is not None


def test_a_restarted_stream_moves_the_clock_after_half_a_second(data_root):
    """Most sensors back at time 0 (a replay restarted): the watch agrees on it after 0.5 s."""
    watch = SensorClockWatch(PRESETS["full"].segments, min_span_s=0.5)
    segments = PRESETS["full"].segments
    for k in range(200):
        for segment in segments:
            if (agreed := watch.offer(segment, _batch(k * 0.05))) is not None:
                assert 0.5 <= k * 0.05 + 0.04 < 0.6 and agreed[0][1].t[0] == 0.0
                return
    raise AssertionError("no clock agreed")
