"""A connection whose request head does not complete within header_timeout_s is answered 408 and closed;
complete requests, kept-alive connections and long requests are not cut (issue 25, item 6)."""

from __future__ import annotations

import json
import re
import socket
import time

import pytest

from server.local import LocalServer

TIMEOUT_S = 0.5


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    db = tmp_path_factory.mktemp("head") / "h.sqlite"
    s = LocalServer(db, evolution="server.noop_evolution", header_timeout_s=TIMEOUT_S, max_claim_wait_s=2.0)
    s.start()
    yield s
    s.stop()


def _connect(server: LocalServer) -> socket.socket:
    sock = socket.create_connection(("127.0.0.1", server.port), timeout=10.0)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return sock


def _read_to_close(sock: socket.socket) -> bytes:
    """Everything the server sends until it closes the connection."""
    data = b""
    while chunk := sock.recv(65536):
        data += chunk
    return data


def _response(sock: socket.socket) -> bytes:
    """One whole response on a kept-alive connection: its head, then content-length bytes of body."""
    data = b""
    while b"\r\n\r\n" not in data:
        data += sock.recv(65536)
    head, _, body = data.partition(b"\r\n\r\n")
    length = int(re.search(rb"content-length: (\d+)", head, re.IGNORECASE).group(1))
    while len(body) < length:
        body += sock.recv(65536)
    return head + b"\r\n\r\n" + body


def _reply(data: bytes) -> tuple[int, dict]:
    head, _, body = data.partition(b"\r\n\r\n")
    return int(head.split()[1]), json.loads(body)


def test_a_partial_request_head_is_answered_408_and_closed(server):
    with _connect(server) as sock:
        start = time.monotonic()
        sock.sendall(b"GET /health HTTP/1.1\r\nHost: x\r\n")  # the head's blank line never comes
        data = _read_to_close(sock)
        waited = time.monotonic() - start
    assert TIMEOUT_S * 0.9 < waited < TIMEOUT_S + 5.0
    status, body = _reply(data)
    assert status == 408 and body == {"detail": "request head: not complete within 0.5 s; connection closed"}


def test_a_head_trickled_a_byte_at_a_time_is_cut_too(server):
    with _connect(server) as sock:
        start = time.monotonic()
        request = b"GET /health HTTP/1.1\r\nHost: x\r\nX-Slow: " + b"a" * 100
        try:
            for byte in request:  # a byte every 0.05 s: each one is news, none completes the head
                sock.sendall(bytes([byte]))
                time.sleep(0.05)
        except (BrokenPipeError, ConnectionResetError):
            pass  # the server closed it mid-trickle
        data = _read_to_close(sock)
    assert time.monotonic() - start < 4.0  # well before the 5 s the trickle would take
    assert _reply(data)[0] == 408


def test_a_silent_connection_is_closed(server):
    with _connect(server) as sock:
        assert _reply(_read_to_close(sock))[0] == 408


def test_complete_requests_long_ones_and_kept_alive_connections_are_served(server):
    with _connect(server) as sock:
        sock.sendall(b"GET /health HTTP/1.1\r\nHost: x\r\n\r\n")
        assert _response(sock).startswith(b"HTTP/1.1 200")
        time.sleep(TIMEOUT_S * 0.5)  # kept alive: the next head has its own full timeout
        body = json.dumps({"worker_id": "w", "limit": 1, "wait_s": 1.5}).encode()
        sock.sendall(
            b"POST /jobs/claim HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
            b"Content-Length: %d\r\n\r\n%s" % (len(body), body)
        )
        start = time.monotonic()
        answer = _response(sock)  # the claim waits 1.5 s on the empty queue: three header timeouts
        assert time.monotonic() - start > 1.0
        assert answer.startswith(b"HTTP/1.1 200") and b'"data":[]' in answer
        sock.sendall(b"GET /health HTTP/1.1\r\nHost: x\r\n")  # then a slow head on the same connection
        assert _reply(_read_to_close(sock))[0] == 408
