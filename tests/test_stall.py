"""The daemon stopped (SIGSTOP) for 3 s while the suit streams, then continued: what Zenoh held
meanwhile arrives at once, and none of it may be published late as ``ok``
(``bench/hostile_traffic.py stall``: ``kneestream serve`` in a process of its own)."""

from pathlib import Path

from bench.hostile_traffic import stall

REPOSITORY = Path(__file__).resolve().parents[1]


def test_after_a_stall_nothing_late_is_published_as_ok(data_root):
    figures = stall(REPOSITORY, data_root)
    assert figures["ok_later_than_0.6_s"] == 0, figures  # max_queue_age_s 0.5 s, plus the transport
    assert figures["frames_skipped"] > 100, figures  # the 3 s stood still: skipped, and counted
    assert figures["ok_in_the_2_s_after"] > 0, figures  # and it estimates again once its window refills
