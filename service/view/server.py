"""The live view's web server: the page, its scripts, and a WebSocket that sends each page what
arrived since its last update, ``PUSH_EVERY_S`` (10 updates a second).

Starlette serves it through uvicorn in a thread of its own, bound to loopback unless asked
otherwise; the plotting library (uPlot) is shipped in ``static/``: no CDN, no network.
"""

import asyncio
import json
import socket
import threading
import time
from pathlib import Path

import uvicorn
import zenoh
from starlette.applications import Starlette
from starlette.responses import FileResponse
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from service.view.live_state import LiveState

STATIC = Path(__file__).with_name("static")
PUSH_EVERY_S = 0.1
DEFAULT_HOST = "127.0.0.1"


def _app(state: LiveState) -> Starlette:
    async def page(_request: object) -> FileResponse:
        return FileResponse(STATIC / "index.html")

    async def updates(websocket: WebSocket) -> None:
        await websocket.accept()
        since, due_s = 0, time.monotonic()
        try:
            while True:
                since, update = state.snapshot(since)
                await websocket.send_text(json.dumps(update))
                # on a schedule, caught up after a late one: 10 a second on average, however long each takes
                due_s += PUSH_EVERY_S
                if due_s < time.monotonic() - 1.0:  # a stall (the machine, the page): the schedule starts anew
                    due_s = time.monotonic()
                await asyncio.sleep(max(0.0, due_s - time.monotonic()))
        except (WebSocketDisconnect, RuntimeError):  # the page went away
            return

    return Starlette(routes=[
        Route("/", page), WebSocketRoute("/updates", updates), Mount("/static", StaticFiles(directory=STATIC)),
    ])  # fmt: skip


class ViewServer:
    """``devices`` ("*": every one the daemons serve) on http://host:port/ until :meth:`close`;
    ``port`` 0: one the system picks (``self.port``)."""

    def __init__(self, session: zenoh.Session, devices: list[str], port: int, host: str = DEFAULT_HOST) -> None:
        self.state = LiveState(session, devices)
        self._socket = socket.create_server((host, port))
        self.host, self.port = host, self._socket.getsockname()[1]
        config = uvicorn.Config(_app(self.state), log_level="warning", lifespan="off", ws="websockets-sansio")
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(target=self._server.run, kwargs={"sockets": [self._socket]},
                                        name="kneestream-view", daemon=True)  # fmt: skip
        self._thread.start()

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    def close(self) -> None:
        self._server.should_exit = True
        self._thread.join(timeout=10.0)
        self._socket.close()
        self.state.close()
