"""The stall watch: a process stopped is a stall, a thread busy is not (service/stall_watch.py)."""

import signal
import subprocess
import sys
import time

from service.stall_watch import StallWatch

WATCHED = """
import sys, time
from service.stall_watch import StallWatch
stalls = []
watch = StallWatch(0.25, lambda a, b: stalls.append(b - a))
print("watching", flush=True)
sys.stdin.readline()
time.sleep(0.2)
watch.close()
print(" ".join(f"{s:.3f}" for s in stalls), flush=True)
"""


def test_a_busy_thread_is_no_stall():
    stalls: list[float] = []
    watch = StallWatch(0.25, lambda a, b: stalls.append(b - a))
    until = time.perf_counter() + 1.0
    while time.perf_counter() < until:  # a worker's long pass: pure Python, holding the interpreter
        sum(range(1000))
    watch.check()
    watch.close()
    assert stalls == [] and watch.stalls == 0


def test_a_stopped_process_is_one_stall_of_its_length():
    pipes = {"stdin": subprocess.PIPE, "stdout": subprocess.PIPE, "text": True}
    watched = subprocess.Popen([sys.executable, "-c", WATCHED], **pipes)
    assert watched.stdout is not None and watched.stdin is not None
    assert watched.stdout.readline().strip() == "watching"
    time.sleep(0.2)
    watched.send_signal(signal.SIGSTOP)
    time.sleep(0.8)
    watched.send_signal(signal.SIGCONT)
    watched.stdin.write("\n")
    watched.stdin.flush()
    stalls = [float(s) for s in watched.stdout.readline().split()]
    watched.wait(timeout=10)
    assert len(stalls) == 1 and 0.75 <= stalls[0] < 1.5, stalls
