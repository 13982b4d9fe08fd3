"""Provides ServiceClient, the HTTP client of workers and commands: timeouts, bearer token, back-off."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Sequence
from typing import Any

import httpx

log = logging.getLogger("voxevo.worker")

RETRY_STATUSES = (502, 503, 504)
REPORT_RETRY_STATUSES = (500, *RETRY_STATUSES)  # a report is kept through any server fault
MAX_RETRY_AFTER_S = 60.0  # the longest Retry-After a client honours
UPLOAD_TYPES = {"video": "video/mp4", "trajectory": "application/octet-stream"}  # POST /jobs/N/<kind>


class ServiceError(Exception):
    """The server refused a request (4xx) or kept failing; the message carries its detail."""

    def __init__(self, message: str, status: int | None = None) -> None:
        super().__init__(message)
        self.status = status


class ServiceClient:
    """Talks to a voxevo server.

    Args:
        base_url: e.g. "http://127.0.0.1:8765".
        token: the bearer token, if the server wants one.
        timeout_s: per-request timeout.
        stop: when set, retry loops give up early.
    """

    def __init__(
        self,
        base_url: str,
        token: str | None = None,
        timeout_s: float = 30.0,
        stop: threading.Event | None = None,
    ) -> None:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self.base_url = base_url.rstrip("/")
        self._http = httpx.Client(base_url=self.base_url, headers=headers, timeout=timeout_s)
        self._stop = stop or threading.Event()
        self._trouble: str | None = None  # the problem last logged, until a request succeeds again

    def close(self) -> None:
        """Close the connection pool."""
        self._http.close()

    def request(
        self,
        method: str,
        path: str,
        retry_for_s: float = 0.0,
        retry_statuses: tuple[int, ...] = RETRY_STATUSES,
        **kwargs: Any,
    ) -> httpx.Response:
        """Send a request, retrying with exponential back-off while the server is unreachable or busy.

        A retried answer's Retry-After (seconds, at most MAX_RETRY_AFTER_S) is the least wait before
        the next try. A spell of trouble is logged once when it starts (and when its kind changes),
        and once when the server answers again.

        Args:
            method: HTTP method.
            path: the path under the base URL.
            retry_for_s: how long to keep retrying connection errors and `retry_statuses` answers
                (inf: forever, until `stop` is set).
            retry_statuses: the answers worth retrying (default 502-504; a 503 says why, e.g. the
                server's disk is full).
            **kwargs: passed to httpx.

        Returns:
            The response (2xx).

        Raises:
            ServiceError: a 4xx/5xx answer, or the server stayed unreachable.
        """
        deadline = time.monotonic() + retry_for_s
        delay = 0.1
        while True:
            wait = delay
            try:
                response = self._http.request(method, path, **kwargs)
                if response.status_code not in retry_statuses:
                    self._recovered()
                    return _checked(response)
                problem = f"HTTP {response.status_code}{_detail(response)}"
                wait = max(delay, _retry_after(response))
            except httpx.TransportError as exc:
                problem = f"{type(exc).__name__}: {exc}"
            if time.monotonic() + wait > deadline or self._stop.is_set():
                raise ServiceError(f"{method} {self.base_url}{path}: {problem}")
            self._trouble_seen(problem, wait)
            self._stop.wait(wait)
            delay = min(delay * 2, 5.0)

    def _trouble_seen(self, problem: str, wait: float) -> None:
        """Log a problem when it starts or changes kind (not at every retry)."""
        kind = problem.split(":")[0]
        if self._trouble != kind:
            log.warning("server unavailable (%s); retrying in %.1f s, then with back-off", problem, wait)
            self._trouble = kind

    def _recovered(self) -> None:
        if self._trouble is not None:
            log.info("the server answers again (after %s)", self._trouble)
            self._trouble = None

    # -- worker calls ---------------------------------------------------------------------------------

    def claim(
        self, worker_id: str, limit: int, retry_for_s: float = float("inf"), wait_s: float = 0.0
    ) -> dict[str, Any]:
        """Lease up to `limit` jobs, waiting up to `wait_s` for one when none is queued; returns the
        server's JobsClaimed answer."""
        body: dict[str, Any] = {"worker_id": worker_id, "limit": limit}
        if wait_s > 0:
            body["wait_s"] = wait_s
        return self.request("POST", "/jobs/claim", retry_for_s, json=body).json()

    def heartbeat(self, worker_id: str, leases: Sequence[dict], timeout_s: float | None = None) -> dict[str, Any]:
        """Extend leases; returns HeartbeatOut (held, lost). `timeout_s` bounds the request (no retry)."""
        extra: dict[str, Any] = {} if timeout_s is None else {"timeout": timeout_s}
        return self.request(
            "POST", "/jobs/heartbeat", 0.0, json={"worker_id": worker_id, "leases": list(leases)}, **extra
        ).json()

    def report(self, worker_id: str, reports: Sequence[dict], retry_for_s: float) -> dict[str, Any]:
        """Post results and failures in one request; returns JobAnswers."""
        body = {"worker_id": worker_id, "reports": list(reports)}
        return self.request("POST", "/jobs/report", retry_for_s, REPORT_RETRY_STATUSES, json=body).json()

    def release(self, worker_id: str, leases: Sequence[dict]) -> list[int]:
        """Give leased jobs back; returns the released ids."""
        body = {"worker_id": worker_id, "leases": list(leases)}
        return self.request("POST", "/jobs/release", 5.0, json=body).json()["released"]

    def upload_render(
        self, kind: str, job_id: int, worker_id: str, lease_token: str, data: bytes, fitness: float | None
    ) -> dict[str, Any]:
        """Complete a render job with its artefact: kind "video" (an MP4; returns the server's VideoAck)
        or "trajectory" (a recorded replay; returns its TrajectoryAck)."""
        params: dict[str, Any] = {"worker_id": worker_id, "lease_token": lease_token}
        if fitness is not None:
            params["fitness"] = repr(fitness)
        headers = {"Content-Type": UPLOAD_TYPES[kind]}
        return self.request(
            "POST", f"/jobs/{job_id}/{kind}", 30.0, params=params, content=data, headers=headers
        ).json()

    # -- user calls -----------------------------------------------------------------------------------

    def submit(self, config_yaml: str, name: str | None = None) -> dict[str, Any]:
        """Start a run from YAML text; returns RunPublic."""
        body: dict[str, Any] = {"config_yaml": config_yaml}
        if name:
            body["name"] = name
        return self.request("POST", "/runs", 10.0, json=body).json()

    def run(self, run_id: int) -> dict[str, Any]:
        """A run's status and progress."""
        return self.request("GET", f"/runs/{run_id}", 10.0).json()

    def best(self, run_id: int, k: int) -> list[dict[str, Any]]:
        """The k best individuals of a run."""
        return self.request("GET", f"/runs/{run_id}/best", 10.0, params={"k": k}).json()["data"]

    def individual(self, individual_id: int) -> dict[str, Any]:
        """One individual with genome and grid."""
        return self.request("GET", f"/individuals/{individual_id}", 10.0).json()

    def generations(self, run_id: int) -> list[dict[str, Any]]:
        """Per-generation statistics of a run."""
        return self.request("GET", f"/runs/{run_id}/generations", 10.0).json()["data"]

    def lineage(self, individual_id: int) -> list[dict[str, Any]]:
        """An individual and its ancestors, nearest first."""
        return self.request("GET", f"/individuals/{individual_id}/lineage", 10.0).json()["data"]

    def health(self, retry_for_s: float = 0.0) -> dict[str, Any]:
        """The health check."""
        return self.request("GET", "/health", retry_for_s).json()


def _retry_after(response: httpx.Response) -> float:
    """The answer's Retry-After in seconds (the delay form; 0 when absent or a date), capped."""
    value = response.headers.get("retry-after", "").strip()
    try:
        seconds = float(value)
    except ValueError:
        return 0.0
    return min(max(seconds, 0.0), MAX_RETRY_AFTER_S) if seconds == seconds else 0.0


def _detail(response: httpx.Response) -> str:
    """`: detail` of a JSON error answer, or nothing."""
    try:
        detail = response.json().get("detail")
    except (ValueError, AttributeError):
        return ""
    return f": {detail}" if isinstance(detail, str) else ""


def _checked(response: httpx.Response) -> httpx.Response:
    if response.is_success:
        return response
    try:
        detail = response.json().get("detail", response.text)
    except ValueError:
        detail = response.text
    raise ServiceError(f"HTTP {response.status_code}: {detail}", response.status_code)
