"""Provides LocalServer, the service on a loopback port in a thread of this process, and free_port."""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path
from typing import Any


def free_port() -> int:
    """A free loopback TCP port."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def port_free(port: int) -> bool:
    """Whether `port` on the loopback address is free to bind."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


class LocalServer:
    """The service on a free loopback port, in a thread of this process."""

    def __init__(self, db: Path, port: int | None = None, **settings: Any) -> None:
        import uvicorn

        from server.app import create_app
        from server.serving import uvicorn_config
        from server.settings import ServerSettings

        self.port = port or free_port()
        self.settings = ServerSettings(db=db, host="127.0.0.1", port=self.port, **settings)
        self.app = create_app(self.settings)
        config = uvicorn_config(self.app, "127.0.0.1", self.port, self.settings.header_timeout_s)
        self._server = uvicorn.Server(config)
        self._server.install_signal_handlers = lambda: None  # the command handles Ctrl-C itself
        self._thread = threading.Thread(target=self._server.run, name="voxevo-server", daemon=True)

    @property
    def url(self) -> str:
        """The base URL."""
        return f"http://127.0.0.1:{self.port}"

    def start(self, timeout_s: float = 30.0) -> None:
        """Start serving and wait until it accepts requests."""
        self._thread.start()
        deadline = time.monotonic() + timeout_s
        while not self._server.started:
            if time.monotonic() > deadline or not self._thread.is_alive():
                raise RuntimeError("the local server did not start")
            time.sleep(0.05)

    def stop(self) -> None:
        """Stop serving and wait for the thread."""
        self._server.should_exit = True
        self._thread.join(timeout=10.0)
