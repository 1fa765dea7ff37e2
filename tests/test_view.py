"""The live view in a real browser: Debian's headless Chromium, driven by Playwright, opens the
page against a live daemon serving two devices from a replay; the plot updates at least 10 times
a second, a silenced sensor turns its indicator and the device's status to degraded within a
second, and a screenshot is taken (``KNEESTREAM_SCREENSHOT=docs/cockpit.png`` keeps it)."""

import os
import shutil
import threading
import time
from pathlib import Path

import pytest

from aepm.weights import default_weights, load_model
from fusion.thigh_training import load_thigh
from fusion.weights import default_thigh_weights
from service.loopback import LoopbackDaemon
from service.replay import ReplayMessage, replay_messages
from service.scenario import walk_suit
from service.view.server import ViewServer
from service.zenoh_session import EPHEMERAL_LOOPBACK, open_session

CHROMIUM = Path("/usr/bin/chromium")  # Debian's package: no browser is ever downloaded
# What a browser needs on a closed network: no first-run, sync, update or background requests.
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]  # fmt: skip
SPEED = 1.0  # the replay, in real time as a suit sends
SILENCED = "l_forearm"  # one sensor AEPM needs and the thigh estimator does not: degraded, not no_input
CUT_MOTION_S = 8.0  # motion time at which it falls silent (after the update rate is measured)


def _browser_or_skip():
    playwright = pytest.importorskip("playwright.sync_api", reason="playwright not installed (.[dev])")
    if not CHROMIUM.is_file():
        pytest.skip(f"no Chromium at {CHROMIUM}: apt-get install chromium (.ci/run does)")
    return playwright


def _paced(
    bench: LoopbackDaemon, messages: list[ReplayMessage], cut_s: float, silenced_at: list[float], cut: threading.Event
) -> None:
    """Send in real time (at SPEED), view1 without its SILENCED sensor from ``cut_s``;
    ``silenced_at``: the wall time (epoch) its first missing message was due; ``cut`` is set then."""
    started, first_s = time.perf_counter(), messages[0].t_s
    for message in messages:
        if (delay := started + (message.t_s - first_s) / SPEED - time.perf_counter()) > 0:
            time.sleep(delay)
        if message.key == f"kneestream/view1/imu/{SILENCED}" and message.t_s >= cut_s:  # view2 sends on
            if not silenced_at:
                silenced_at.append(time.time())
                cut.set()
            continue
        bench.session.put(message.key, message.payload)


def test_the_live_view_plots_updates_and_shows_a_silent_sensor_within_a_second(data_root, tmp_path):
    playwright_api = _browser_or_skip()
    recording, suit = walk_suit(data_root / "h36m/S5/walking_1.txt.xz", 550)  # 11 s of motion
    cut_s = suit.motion_start_s + CUT_MOTION_S
    one = replay_messages("view1", suit, recording, 5)
    other = [ReplayMessage(m.t_s, m.key.replace("/view1/", "/view2/"), m.payload) for m in one]
    silenced_at: list[float] = []
    cut = threading.Event()
    messages = sorted(one + [m for m in other if "/imu/" in m.key], key=lambda m: m.t_s)
    # as serve runs: with the thigh estimator, which carries on while AEPM has a sensor missing
    thigh = load_thigh(default_thigh_weights())
    bench = LoopbackDaemon(load_model(default_weights("full")), "view1", thigh=thigh, devices=["view1", "view2"])
    session = open_session("peer", [EPHEMERAL_LOOPBACK], [bench.endpoint])
    server = ViewServer(session, ["*"], 0)
    sender = threading.Thread(target=_paced, args=(bench, messages, cut_s, silenced_at, cut))
    try:
        with playwright_api.sync_playwright() as playwright:
            browser = playwright.chromium.launch_persistent_context(
                str(tmp_path / "profile"), executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_FLAGS,
                viewport={"width": 1180, "height": 560},
            )  # fmt: skip
            page = browser.new_page()
            page.goto(server.url)
            page.wait_for_selector("#connection[data-connected=true]", timeout=20_000)
            sender.start()
            # the plot updates: the newest estimate drawn moves on, at least 10 times a second
            page.wait_for_function("window.cockpit.cards.view1 && window.cockpit.cards.view1.lastT !== null",
                                   timeout=30_000)  # fmt: skip
            before = page.evaluate("[performance.now(), cockpit.updates, cockpit.cards.view1.lastT]")
            page.wait_for_timeout(3000)
            after = page.evaluate("[performance.now(), cockpit.updates, cockpit.cards.view1.lastT]")
            updates_per_s = (after[1] - before[1]) / ((after[0] - before[0]) / 1000)
            assert after[2] > before[2] and updates_per_s >= 9.5  # the schedule is 10/s; a frame's jitter aside
            assert page.evaluate("cockpit.cards.view2.lastT") is not None  # both devices plotted on the page
            # before the cut: the sensor is live and the device ok
            page.wait_for_function(f"""document.querySelector('[data-device=view1] [data-sensor={SILENCED}]')
                                   .dataset.live === 'true' &&
                                   document.querySelector('[data-device=view1] .state').dataset.state === 'ok'""",
                                   timeout=10_000)  # fmt: skip
            # A loaded machine can stall the sender for a moment before the cut, and the view then
            # rightly shows the sensor silent; what is measured is the time from the cut itself.
            assert cut.wait(timeout=30), "the sender never reached the cut"
            seen_ms = page.wait_for_function(f"""(() => {{
                const dot = document.querySelector('[data-device=view1] [data-sensor={SILENCED}]');
                const state = document.querySelector('[data-device=view1] .state').dataset.state;
                return dot.dataset.live === 'false' && state === 'degraded' ? Date.now() : false;
            }})""", polling="raf", timeout=30_000).json_value()  # fmt: skip
            assert seen_ms / 1000 - silenced_at[0] < 1.0  # the "within a second"
            shot = tmp_path / "cockpit.png"
            page.screenshot(path=str(shot))
            browser.close()
        assert shot.stat().st_size > 10_000
        if keep := os.environ.get("KNEESTREAM_SCREENSHOT"):
            shutil.copy(shot, keep)
    finally:
        if sender.is_alive():
            sender.join(timeout=30)
        server.close()
        session.close()
        bench.close()
