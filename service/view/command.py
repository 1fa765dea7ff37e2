"""``kneestream view``: the live page, from its own process beside the daemons."""

import argparse
import signal
import sys
import threading

from service.settings import DEFAULT_LISTEN
from service.view.server import DEFAULT_HOST, ViewServer
from service.zenoh_session import EPHEMERAL_LOOPBACK, open_session

DEFAULT_PORT = 8470


def add_view_command(commands: argparse._SubParsersAction) -> None:
    view = commands.add_parser("view", help="a live page of every device: estimate, status, sensors, counters")
    view.add_argument("--devices", type=lambda text: text.split(","), default=["*"],
                      help='devices shown, "a,b" (default "*": every one the daemons serve)')  # fmt: skip
    view.add_argument("--port", type=int, default=DEFAULT_PORT)
    view.add_argument("--host", default=DEFAULT_HOST, help="the address to bind (default: loopback only)")
    view.add_argument("--connect", action="append")
    view.add_argument("--mode", choices=("peer", "client"), default="peer")
    view.set_defaults(run=run_view)


def run_view(args: argparse.Namespace) -> int:
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    listen = [EPHEMERAL_LOOPBACK] if args.mode == "peer" else []
    session = open_session(args.mode, listen, args.connect or [DEFAULT_LISTEN])
    try:
        server = ViewServer(session, args.devices, args.port, args.host)
    except OSError as error:
        session.close()
        raise ValueError(f"cannot serve the view on {args.host}:{args.port}: {error.strerror}") from None
    print(f"kneestream view: {server.url}", file=sys.stderr, flush=True)
    try:
        while not stop.wait(0.1):
            pass
    finally:
        server.close()
        session.close()
    return 0
