"""Provides ThrowawayCluster: a PostgreSQL cluster in a temporary folder, for tests and `voxevo bench-queue --postgres`.

It uses Debian's binaries (/usr/lib/postgresql/<version>/bin, the `postgresql` package), or initdb and
pg_ctl on PATH: initdb into the folder, pg_ctl start on a free loopback port and a socket in the folder,
with fsync off (its data is thrown away), stop (immediate) and remove the folder. As root the server
runs as the unprivileged `postgres` user, since initdb refuses root.
"""

from __future__ import annotations

import glob
import itertools
import os
import pwd
import shutil
import subprocess
import tempfile
from pathlib import Path

from server.local import free_port

USER = "voxevo"  # the cluster's superuser (trust authentication, loopback only)


class ClusterUnavailable(RuntimeError):
    """No cluster can be made here; the message says why."""


def postgres_bin() -> Path | None:
    """The folder of the newest Debian PostgreSQL binaries, or of those on PATH; None when absent."""
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"), key=lambda p: int(Path(p).parts[4]))
    if found:
        return Path(found[-1]).parent
    on_path = shutil.which("initdb")
    return Path(on_path).resolve().parent if on_path else None


class ThrowawayCluster:
    """A running cluster: `url(db)` names one of its databases, `new_database()` makes one.

    Raises:
        ClusterUnavailable: no PostgreSQL binaries, or root without a `postgres` user.
    """

    def __init__(self, max_connections: int = 300) -> None:
        bindir = postgres_bin()
        if bindir is None:
            raise ClusterUnavailable("no PostgreSQL binaries (apt-get install postgresql)")
        self.bindir = bindir
        self.max_connections = max_connections
        self._user: list[str] = []
        if os.geteuid() == 0:
            try:
                pwd.getpwnam("postgres")
            except KeyError:
                raise ClusterUnavailable("running as root and there is no unprivileged 'postgres' user") from None
            self._user = ["runuser", "-u", "postgres", "--"]
        self.folder = Path(tempfile.mkdtemp(prefix="voxevo-pg-"))
        if self._user:
            shutil.chown(self.folder, "postgres")
        self.data = self.folder / "data"
        self.port = free_port()
        self._names = itertools.count()

    def _run(self, *cmd: str) -> None:
        done = subprocess.run([*self._user, *cmd], capture_output=True, text=True, check=False, cwd="/")
        if done.returncode != 0:
            raise ClusterUnavailable(f"{' '.join(cmd)}: {done.stderr.strip() or done.stdout.strip()}")

    def start(self) -> ThrowawayCluster:
        """initdb, then pg_ctl start (waiting until it accepts connections)."""
        self._run(str(self.bindir / "initdb"), "-D", str(self.data), "-U", USER, "-A", "trust", "-E", "UTF8",
                  "--no-sync", "--no-instructions")
        self.resume()
        return self

    def pause(self) -> None:
        """Stop the server (fast shutdown), keeping its data: an outage that `resume` ends."""
        self._run(str(self.bindir / "pg_ctl"), "-D", str(self.data), "-m", "fast", "-w", "stop")

    def resume(self) -> None:
        """pg_ctl start on the same port (waiting until it accepts connections)."""
        options = (f"-c listen_addresses=127.0.0.1 -p {self.port} -k {self.folder} -c fsync=off "
                   f"-c synchronous_commit=off -c full_page_writes=off -c max_connections={self.max_connections}")
        self._run(str(self.bindir / "pg_ctl"), "-D", str(self.data), "-o", options, "-l",
                  str(self.folder / "log"), "-w", "start")

    def postmaster_pid(self) -> int:
        """The server's main process id (its backends are its children)."""
        return int((self.data / "postmaster.pid").read_text().split()[0])

    def stop(self) -> None:
        """pg_ctl stop (immediate) and remove the folder: the data is thrown away."""
        try:
            if (self.data / "postmaster.pid").exists():
                self._run(str(self.bindir / "pg_ctl"), "-D", str(self.data), "-m", "immediate", "stop")
        finally:
            shutil.rmtree(self.folder, ignore_errors=True)

    def url(self, database: str = "postgres") -> str:
        """The URL of one of the cluster's databases."""
        return f"postgresql://{USER}@127.0.0.1:{self.port}/{database}"

    def new_database(self, prefix: str = "t") -> str:
        """Create an empty database; returns its URL."""
        import psycopg

        name = f"{prefix}_{next(self._names)}"
        with psycopg.connect(self.url(), autocommit=True) as admin:
            admin.execute(f"CREATE DATABASE {name} TEMPLATE template0")
        return self.url(name)
