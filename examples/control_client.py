"""A prosthesis controller's side: subscribe to kneestream's knee estimates with plain eclipse-zenoh.

Nothing here imports kneestream; the payload is the JSON of docs/wire-format.md. Run a daemon (and
a replay) first, for instance `kneestream demo`, or:

    kneestream serve --device knee1 &
    kneestream replay ../shared/data/h36m/S5/walking_1.txt.xz --format h36m --device knee1 &
    python examples/control_client.py --device knee1 --connect tcp/127.0.0.1:7447

Only an estimate whose status is "ok" (or, with care, "degraded") should move the knee; the
variance says how far to trust it.
"""

import argparse
import json
import threading

import zenoh


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="demo")
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447")
    parser.add_argument("--seconds", type=float, default=30.0)
    args = parser.parse_args()

    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")  # nothing leaves this machine unasked
    config.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
    config.insert_json5("connect/endpoints", json.dumps([args.connect]))
    session = zenoh.open(config)

    def on_estimate(sample: zenoh.Sample) -> None:
        estimate = json.loads(sample.payload.to_bytes())
        usable = estimate["status"] in ("ok", "degraded")
        command = f"knee -> {estimate['angle_deg']:6.1f} deg" if usable else "hold (no trusted estimate)"
        sigma = estimate["var_deg2"] ** 0.5
        print(f"t {estimate['t']:8.2f} s  {estimate['status']:<11} {command}  (±{sigma:.1f} deg, "
              f"{estimate['latency_ms']:.1f} ms)")  # fmt: skip

    subscriber = session.declare_subscriber(f"kneestream/{args.device}/knee/estimate", on_estimate)
    for reply in session.get(f"kneestream/{args.device}/status"):
        if reply.ok is not None:
            print("daemon status:", reply.ok.payload.to_bytes().decode())
    threading.Event().wait(args.seconds)
    subscriber.undeclare()
    session.close()  # always close: an open session with a callback keeps the process alive


if __name__ == "__main__":
    main()
