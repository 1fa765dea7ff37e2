"""The researcher's cockpit on the command line: ``record`` and ``view``, and what ``serve``
runs beside its daemon (``--record DIR``, ``--http PORT``), each off the daemon's worker."""

import argparse
import logging
from collections.abc import Callable
from pathlib import Path

import zenoh

from service.recording.commands import add_record_command, add_rotation_flags, start_recording
from service.view.command import add_view_command
from service.view.server import DEFAULT_HOST, ViewServer

log = logging.getLogger("kneestream.serve")


def add_cockpit_commands(commands: argparse._SubParsersAction) -> None:
    add_record_command(commands)
    add_view_command(commands)


def add_serve_flags(serve: argparse.ArgumentParser) -> None:
    serve.add_argument("--record", type=Path, help="record every device into this folder (one MCAP per session)")
    add_rotation_flags(serve)
    serve.add_argument("--http", type=int, help="serve the live view on this port (loopback)")
    serve.add_argument("--http-host", default=DEFAULT_HOST, help="the view's address (default: loopback only)")


Closer = Callable[[], None]


def start_beside_daemon(args: argparse.Namespace, session: zenoh.Session, devices: list[str]) -> list[Closer]:
    """The recorder and the view that ``serve`` was asked for, on the daemon's session; returns
    what closes them. A view that cannot bind is a one-line error: the daemon serves on."""
    closers: list[Closer] = []
    recorder = start_recording(args, session, devices)
    if recorder is not None:
        closers.append(recorder.close)
    if args.http is not None:
        try:
            server = ViewServer(session, devices, args.http, args.http_host)
        except OSError as error:
            log.error(f'{{"event": "no_view", "port": {args.http}, "error": "{error.strerror}"}}')
        else:
            log.info(f'{{"event": "view", "url": "{server.url}"}}')
            closers.append(server.close)
    return closers
