"""Provides the worker's health files: each worker process keeps its own fresh, and a probe checks them.

`voxevo worker --health-file PATH` makes every worker process write `PATH.<pid>` every HEALTH_EVERY_S
from a thread of its own, and remove it when it stops cleanly. `voxevo worker --health-file PATH
--check-health` (a Kubernetes exec probe, deploy/kubernetes/) passes while at least one such file
exists and every one was written within `max_age_s`. A worker process that died (killed by the
kernel's OOM killer, say) or that stopped running Python (frozen, or a native call holding the GIL)
leaves its file to go stale, so the probe fails and the scheduler restarts the container. A worker
waiting on an unreachable server is alive (it backs off and retries), so it stays healthy.
"""

from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path

__all__ = ["HEALTH_EVERY_S", "HEALTH_MAX_AGE_S", "HealthBeat", "check_health", "clear_health"]

HEALTH_EVERY_S = 5.0  # how often a worker process rewrites its file
EVERY_ENV = "VOXEVO_HEALTH_EVERY_S"  # overrides HEALTH_EVERY_S (tests)
HEALTH_MAX_AGE_S = 60.0  # a file older than this is a worker process that died or froze


def _files(base: Path) -> list[Path]:
    """The per-process files of `base`: `base.<pid>`."""
    if not base.parent.is_dir():
        return []
    prefix = base.name + "."
    return sorted(p for p in base.parent.iterdir() if p.name.startswith(prefix) and p.name[len(prefix):].isdigit())


class HealthBeat:
    """A daemon thread that rewrites this process's health file until stopped; a no-op without a path."""

    def __init__(self, base: str | os.PathLike[str] | None, every_s: float | None = None) -> None:
        self.path = None if base is None else Path(f"{os.fspath(base)}.{os.getpid()}")
        self._every_s = float(os.environ.get(EVERY_ENV) or HEALTH_EVERY_S) if every_s is None else every_s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> HealthBeat:
        """Write the file once now, then every `every_s` on a daemon thread."""
        if self.path is not None:
            self.write()
            self._thread = threading.Thread(target=self._run, name="voxevo-health", daemon=True)
            self._thread.start()
        return self

    def write(self) -> None:
        """Replace the file atomically with this process's id and the time (a reader never sees half)."""
        if self.path is None:
            return
        tmp = self.path.with_name(f".{self.path.name}.tmp")
        tmp.write_text(json.dumps({"pid": os.getpid(), "written": time.time()}))
        os.replace(tmp, self.path)

    def _run(self) -> None:
        while not self._stop.wait(self._every_s):
            try:
                self.write()
            except OSError:  # a full or vanished directory: the file goes stale, the probe says so
                continue

    def stop(self) -> None:
        """Stop the thread and remove the file: a worker that stopped cleanly leaves nothing stale."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=self._every_s + 1.0)
        if self.path is not None:
            self.path.unlink(missing_ok=True)


def clear_health(base: str | os.PathLike[str]) -> None:
    """Remove the files a previous worker left at `base` (one killed leaves its file behind)."""
    for path in _files(Path(base)):
        path.unlink(missing_ok=True)


def check_health(base: str | os.PathLike[str], max_age_s: float = HEALTH_MAX_AGE_S,
                 now: float | None = None) -> list[str]:
    """What is wrong with the worker processes writing `base.<pid>`; empty when they are all healthy.

    Args:
        base: the path given to `voxevo worker --health-file`.
        max_age_s: the oldest a file may be.
        now: the time to judge by (default: now).

    Returns:
        One line per problem: no file at all, or a file not rewritten within `max_age_s`.
    """
    now = time.time() if now is None else now
    files = _files(Path(base))
    if not files:
        return [f"no worker process has written {base}.<pid> (not started yet, or all stopped)"]
    problems = []
    for path in files:
        try:
            text = path.read_text()
        except FileNotFoundError:  # its process stopped cleanly since the listing
            continue
        try:
            written = float(json.loads(text)["written"])
        except (ValueError, KeyError, TypeError):  # not ours, or damaged: judge it by its mtime
            written = path.stat().st_mtime
        if now - written > max_age_s:
            problems.append(f"{path}: not rewritten for {now - written:.0f} s (limit {max_age_s:g} s): "
                            f"worker process {path.name.rsplit('.', 1)[1]} died or froze")
    return problems
