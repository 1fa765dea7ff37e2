"""Load: a burst of 10x the message rate into a real daemon that stands still a while, and the inbox that bounds it."""

import time

import numpy as np

from aepm.windows import MODEL_RATE_HZ
from bench.service_burst import MAX_TAIL_S, TAIL_IN_PRESENT_S, burst
from service.inbox import Inbound, Inbox
from service.settings import ServeSettings
from service.traffic import messages_accounted
from tests.test_service import _free_port

MAX_QUEUE_AGE_S = ServeSettings().max_queue_age_s  # the burst's daemon runs on the defaults
BATCH_S = 5 / 100.0  # the burst's messages: 5 samples at 100 Hz (bench/service_burst.py)


def test_the_inbox_drops_the_oldest_first_and_counts_them():
    inbox = Inbox(max_messages=3)
    for k in range(5):
        inbox.put(Inbound("imu", "a" if k < 2 else "b", "pelvis", str(k).encode(), float(k)))
    assert [item.payload for item in inbox.take(0.0, 10)] == [b"2", b"3", b"4"]
    assert inbox.dropped == {"a": 2}
    inbox.close()
    assert inbox.take(1.0, 10) == [] and inbox.closed
    aging = Inbox(max_messages=10, max_age_s=0.5)
    now = time.perf_counter()
    for k, age_s in enumerate((2.0, 1.0, 0.1, 0.0)):
        aging.put(Inbound("imu", "a", "pelvis", str(k).encode(), now - age_s))
    assert [item.payload for item in aging.take(0.0, 10)] == [b"2", b"3"] and aging.dropped == {"a": 2}
    # drops of a device not served count on "": memory does not grow with the names that arrive
    served = Inbox(max_messages=1, known={"a"}.__contains__)
    for k in range(100):
        served.put(Inbound("imu", f"name{k}", "pelvis", b"", float(k)))
    served.put(Inbound("imu", "a", "pelvis", b"", 100.0))
    served.put(Inbound("imu", "a", "pelvis", b"", 101.0))
    assert served.dropped == {"": 100, "a": 1}
    served.release("a")
    assert served.dropped == {"": 101}
    # a drop while the worker reads a pass is of a newer message: behind the next pass, not this one
    reading = Inbox(max_messages=2)
    for k in range(2):
        reading.put(Inbound("imu", "a", "pelvis", str(k).encode(), float(k)))
    assert [item.payload for item in reading.take(0.0, 1)] == [b"0"]
    for k in (2, 3):
        reading.put(Inbound("imu", "a", "pelvis", str(k).encode(), float(k)))  # 3 drops 1
    assert reading.dropped_of("a") == 1 and reading.dropped_before_taken_of("a") == 0
    assert [item.payload for item in reading.take(0.0, 10)] == [b"2", b"3"]
    assert reading.dropped_before_taken_of("a") == 1
    # the pass's count is its own, not the live one: later drops show from the next pass on
    for k in (4, 5, 6):
        reading.put(Inbound("imu", "a", "pelvis", str(k).encode(), float(k)))  # 6 drops 4
    assert reading.dropped_of("a") == 2 and reading.dropped_before_taken_of("a") == 1
    assert [item.payload for item in reading.take(0.0, 1)] == [b"5"]
    assert reading.dropped_before_taken_of("a") == 2
    assert [item.payload for item in reading.take(0.0, 1)] == [b"6"]  # a pass without drops
    assert reading.dropped_before_taken_of("a") == 2


def test_a_burst_is_dropped_oldest_first_counted_and_memory_stays_bounded(data_root):
    # The worker stands still for 1 s in the middle (as a process does when the machine's other work
    # takes its core): the drops then do not depend on this machine's speed. Without it, since the
    # live path got faster (2026-12-24), a 2-core machine keeps up with the burst and drops nothing.
    # Four devices at once: their messages interleave in the inbox, and drops fall among newer
    # messages while the worker reads older ones.
    r = burst(data_root, f"tcp/127.0.0.1:{_free_port()}", max_queued=2000, devices=4, stall_s=1.0)
    counters = r["counters"]
    assert r["rate_per_s"] > 5 * 4 * 240  # a burst indeed: 240 messages/s is one suit's real time
    assert counters["dropped_overload"] > 0 and counters["accepted"] > 0 and r["queued_max"] <= 2000
    assert messages_accounted(counters) == r["sent"]  # all told of, each once
    # A gap left by drops is no clock of a sensor's own: nothing ahead, no clock moved, no recalibration
    # (the resync after drops was once spent on the batches before the gap, not after it)
    moved = ("rejected_ahead", "clock_corrections", "clock_restarts", "internal_errors")
    assert not {k: counters[k] for k in moved if counters.get(k)}
    before_mb, peak_mb, _ = r["rss_mb"]
    assert peak_mb - before_mb < 300  # the inbox holds 2000 messages of 1.5 kB
    assert r["status_reply_s"] < 2.0  # the daemon answers while it drowns
    estimates = [e for e in r["estimates"] if e["status"] != "calibrating"]
    assert all(np.isfinite(e["angle_deg"]) and e["var_deg2"] > 0 for e in estimates)
    # The burst ends as a real one does, the suit going on in real time until the daemon is back
    # in the present: TAIL_IN_PRESENT_S of frames published in a row after the burst (how soon
    # depends on the machine, not on chance: the backlog is worked off at the daemon's speed;
    # MAX_TAIL_S at most). The last frame the suit completed is published (none of its end lost:
    # the frame of the grid behind every sensor's newest sample, within a batch and a frame of it).
    assert r["back_in_present_s"] < MAX_TAIL_S - TAIL_IN_PRESENT_S, r["back_in_present_s"]
    assert r["last_sent_t_s"] - BATCH_S - 1 / MODEL_RATE_HZ <= estimates[-1]["t"] <= r["last_sent_t_s"]
    # After the burst, each frame at most once, and each in time by the daemon's own clock: within
    # max_queue_age_s of its message (a frame later than that is skipped, never published).
    after = [e for e in estimates if e["t"] > r["burst_end_s"]]
    assert np.all(np.diff([e["t"] for e in after]) > 0)
    assert after[-1]["status"] in ("ok", "degraded")
    assert all(e["latency_ms"] <= 1e3 * MAX_QUEUE_AGE_S for e in after), max(e["latency_ms"] for e in after)
