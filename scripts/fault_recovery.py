"""Faults around a running daemon and how it recovers: the figures behind tests/test_faults.py.

    python scripts/fault_recovery.py [--data ../shared/data]

20 s of Human3.6M S5 walking (synthetic `full` suit, mems noise, seed 0, 5 samples per message)
through a real daemon on loopback, configured as ``kneestream serve`` is by default (the shipped
AEPM, thigh estimator and variance calibration); each fault happens at 8 s of motion. Per fault: the statuses
published from the fault until recovery, when the first `ok` estimate came (sensor time after
the fault ended), and the RMSE of the estimates from 3 s after that against a clean run's.
"""

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import torch

from aepm.weights import default_weights, load_model
from fusion.thigh_training import load_thigh
from fusion.variance import load_calibrations
from fusion.weights import default_calibrations, default_thigh_weights
from imu_pose.datasets import NO_SHARED_DATA, default_data_root
from service.loopback import AS_FAST_AS_POSSIBLE, LoopbackDaemon, free_endpoint
from service.messages import KneeEstimate
from service.replay import ReplayMessage, replay_messages, retimed
from service.scenario import walk_suit
from service.zenoh_session import open_session

UPPER_BODY = ("sternum", "head", "l_shoulder", "r_shoulder", "l_upper_arm", "r_upper_arm", "l_forearm", "r_forearm")
SETTINGS = {**AS_FAST_AS_POSSIBLE, "input_timeout_s": 0.3}


def _silent(messages: list[ReplayMessage], segments: tuple[str, ...], start_s: float, end_s: float) -> list:
    return [m for m in messages if not (m.key.rsplit("/", 1)[1] in segments and start_s <= m.t_s < end_s)]


def _summary(estimates: list[KneeEstimate], fault_s: float, back_s: float, clean: dict[int, float]) -> str:
    live = [e for e in estimates if e.status != "no_input" or e.t >= fault_s]
    during = Counter(e.status for e in live if fault_s < e.t < back_s + 2.0 and e.status != "ok")
    first_ok = next((e.t - back_s for e in live if e.t >= back_s and e.status == "ok"), None)
    settled_s = back_s + (first_ok or 0.0) + 3.0
    late = [e.angle_deg - clean[round(e.t * 50)] for e in live
            if first_ok is not None and e.t > settled_s and e.status == "ok" and round(e.t * 50) in clean]  # fmt: skip
    statuses = ", ".join(f"{k} {v}" for k, v in sorted(during.items())) or "ok throughout"
    recovered = "never" if first_ok is None else f"{first_ok:.2f} s"
    difference = f"{np.sqrt(np.mean(np.square(late))):.2f}" if late else "-"
    return f"| {statuses} | {recovered} | {difference} |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, help="default: the shared data")
    args = parser.parse_args()
    args.data = args.data or default_data_root() or sys.exit(NO_SHARED_DATA)
    torch.set_num_threads(1)
    recording, suit = walk_suit(args.data / "h36m/S5/walking_1.txt.xz", 1000)
    messages = [m for m in replay_messages("fault", suit, recording, 5) if "/imu/" in m.key]
    model, thigh = load_model(default_weights("full")), load_thigh(default_thigh_weights())
    calibrations = load_calibrations(default_calibrations("full"))
    cut_s = suit.motion_start_s + 8.0

    def run(send, **settings) -> tuple[list[KneeEstimate], dict]:
        bench = LoopbackDaemon(model, "fault", thigh=thigh, calibrations=calibrations, **{**SETTINGS, **settings})
        send(bench)
        return bench.estimates, bench.close()

    clean_estimates, _ = run(lambda b: b.send(messages), input_timeout_s=30.0)
    clean = {round(e.t * 50): e.angle_deg for e in clean_estimates if e.status != "calibrating"}
    print("| fault (at 8 s of motion) | statuses published, other than ok | first ok after it ends | "
          "RMSE from 3 s later against the clean run (deg) |\n|---|---|---:|---:|")  # fmt: skip
    for name, segments, span_s in (("l_forearm silent 0.5 s", ("l_forearm",), 0.5),
                                   ("l_forearm silent 5 s", ("l_forearm",), 5.0),
                                   ("r_thigh silent 5 s", ("r_thigh",), 5.0),
                                   ("upper body (8 sensors) silent 5 s", UPPER_BODY, 5.0)):  # fmt: skip
        faulty = _silent(messages, segments, cut_s, cut_s + span_s)
        estimates, _ = run(lambda b, m=faulty: b.send(m))
        print(f"| {name} " + _summary(estimates, cut_s, cut_s + span_s, clean))

    def replay_restarted(bench: LoopbackDaemon) -> None:
        bench.send([m for m in messages if m.t_s < cut_s])
        time.sleep(0.6)
        bench.send(messages)

    estimates, status = run(replay_restarted)
    again = [e for e in estimates if e.t < cut_s - 0.5 or e.status != "no_input"]
    restart = next(i for i in range(1, len(again)) if again[i].t < again[i - 1].t - 1.0)
    first_ok = next(e.t for e in again[restart:] if e.status == "ok") - messages[0].t_s
    print(f"| replay killed, silent 0.6 s, restarted from time 0 | no_input then calibrating "
          f"({status['counters'].get('clock_restarts', 0)} clock restart) | {first_ok:.2f} s after its first "
          "message (the protocol, then AEPM's window) | 0 (the clean run's numbers) |")  # fmt: skip

    after = [m for m in messages if m.t_s >= cut_s]
    for kept, state_dir in ((True, Path("runs/fault-state")), (False, None)):
        if kept:
            run(lambda b: b.send([m for m in messages if m.t_s < cut_s]), state_dir=state_dir)
        estimates, _ = run(lambda b: b.send(after), state_dir=state_dir)
        name = "daemon killed and restarted, " + ("calibration kept (--state-dir)" if kept else "nothing kept")
        print(f"| {name} " + _summary(estimates, cut_s - 0.01, cut_s, clean))

    def router_restarted(endpoint: str):
        def send(bench: LoopbackDaemon) -> None:
            nonlocal router
            bench.send([m for m in messages if m.t_s < cut_s])
            router.close()
            time.sleep(1.0)
            router = open_session("router", [endpoint], [])
            bench.wait_reachable()  # the clients reconnect
            time.sleep(0.5)
            bench.send([m for m in messages if m.t_s >= cut_s + 2.0])

        router = open_session("router", [endpoint], [])
        estimates, status = run(send, mode="client", endpoint=endpoint)
        router.close()
        return estimates, status

    estimates, status = router_restarted(free_endpoint())
    print(
        "| router restarted (daemon a client; 1 s down, 2 s of samples lost) "
        + _summary(estimates, cut_s, cut_s + 2.0, clean)
    )
    for name, retime in (("l_forearm clock jumps +0.5 s", lambda t: t + 0.5),
                         ("l_forearm clock jumps -0.5 s", lambda t: t - 0.5),
                         ("l_forearm clock jumps +3 s", lambda t: t + 3.0),
                         ("l_forearm clock runs 3 % fast", lambda t: cut_s + (t - cut_s) * 1.03)):  # fmt: skip
        estimates, status = run(lambda b, r=retime: b.send(retimed(messages, "l_forearm", cut_s, r)))
        corrections = status["counters"].get("clock_corrections", 0)
        print(
            f"| {name} ({corrections} correction{'s' if corrections != 1 else ''}) "
            + _summary(estimates, cut_s, cut_s, clean)
        )


if __name__ == "__main__":
    main()
