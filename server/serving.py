"""Provides the uvicorn config the service runs under, with a header timeout: a connection whose
request head does not complete within `header_timeout_s` is answered 408 and closed.

uvicorn closes a kept-alive connection only while it is silent (`timeout_keep_alive`), and a new
connection never: one that sends a byte of its head now and then (slowloris) or nothing at all would
hold its socket for ever, and enough of them hold every file descriptor the server has. The timer is
armed when a connection opens and again when a response completes (the next request's head), and
disarmed when a request head is complete, so a long request (a waiting claim, an upload) is not cut.
"""

from __future__ import annotations

import asyncio
import json
from typing import Any

HEADER_TIMEOUT_S = 10.0  # ServerSettings.header_timeout_s's default


def timeout_reply(timeout_s: float) -> bytes:
    """The raw 408 a connection gets when its request head did not complete in time."""
    body = json.dumps({"detail": f"request head: not complete within {timeout_s:g} s; connection closed"})
    head = (
        "HTTP/1.1 408 Request Timeout\r\ncontent-type: application/json\r\n"
        f"content-length: {len(body)}\r\nconnection: close\r\n\r\n"
    )
    return (head + body).encode("ascii")


def header_timeout_protocol(timeout_s: float, base: type[asyncio.Protocol] | None = None) -> type[Any]:
    """uvicorn's HTTP protocol (`base`, default the one uvicorn picks) with the header timeout.

    Works on any uvicorn protocol that keeps its request's RequestResponseCycle in `cycle` and calls
    `on_response_complete` (h11's and httptools'): a new `cycle` means a request head completed.
    """
    if base is None:
        from uvicorn.protocols.http.auto import AutoHTTPProtocol

        base = AutoHTTPProtocol
    reply = timeout_reply(timeout_s)

    class HeaderTimeoutProtocol(base):  # type: ignore[valid-type,misc]
        """The base protocol, closing connections whose request head is too slow."""

        _head_timer: asyncio.TimerHandle | None = None
        _head_cycle: Any = None  # the cycle when the timer was armed; a new one: the head completed

        def connection_made(self, transport: Any) -> None:
            super().connection_made(transport)
            self._arm_head_timer()

        def data_received(self, data: bytes) -> None:
            super().data_received(data)
            self._head_seen()

        def on_response_complete(self) -> None:
            done = self.cycle
            super().on_response_complete()
            if self.cycle is done and not self.transport.is_closing():
                self._arm_head_timer()  # for the next request on this kept-alive connection
            # else a pipelined request's head was already there, or the connection closes

        def connection_lost(self, exc: Exception | None) -> None:
            self._disarm_head_timer()
            super().connection_lost(exc)

        def _arm_head_timer(self) -> None:
            self._disarm_head_timer()
            self._head_cycle = self.cycle
            self._head_timer = asyncio.get_running_loop().call_later(timeout_s, self._head_timed_out)

        def _disarm_head_timer(self) -> None:
            if self._head_timer is not None:
                self._head_timer.cancel()
                self._head_timer = None

        def _head_seen(self) -> None:
            if self._head_timer is not None and self.cycle is not self._head_cycle:
                self._disarm_head_timer()

        def _head_timed_out(self) -> None:
            self._head_timer = None
            if self.transport.is_closing() or self.cycle is not self._head_cycle:
                return
            self.transport.write(reply)
            self.transport.close()

    return HeaderTimeoutProtocol


def uvicorn_config(app: Any, host: str, port: int, header_timeout_s: float = HEADER_TIMEOUT_S) -> Any:
    """The uvicorn.Config every command serves `app` with (warnings only; the header timeout)."""
    import uvicorn

    return uvicorn.Config(
        app, host=host, port=port, log_level="warning", http=header_timeout_protocol(header_timeout_s)
    )
