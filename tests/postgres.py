"""A throwaway PostgreSQL cluster for the tests that run on both stores (a pytest plugin: tests/conftest.py).

Debian's binaries (/usr/lib/postgresql/<version>/bin, the `postgresql` package that .ci/run installs)
make a cluster in a temporary folder once per test session (per xdist worker), listening on a free
loopback port and a socket in that folder, with fsync off; each test gets a database of its own, and
the cluster is stopped and its folder removed at the end. As root the server runs as the unprivileged
`postgres` user (initdb refuses root). Nothing is mocked: where no binaries are found, the PostgreSQL
cases are skipped with the reason.
"""

from __future__ import annotations

import glob
import itertools
import os
import pwd
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from server.local import free_port

USER = "voxevo"  # the cluster's superuser (trust authentication, loopback only)


def postgres_bin() -> Path | None:
    """The folder of the newest Debian PostgreSQL binaries, or of those on PATH; None when absent."""
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"), key=lambda p: int(Path(p).parts[4]))
    if found:
        return Path(found[-1]).parent
    on_path = shutil.which("initdb")
    return Path(on_path).resolve().parent if on_path else None


class Cluster:
    """A running cluster in `folder`: `url(db)` names one of its databases, `new_database()` makes one."""

    def __init__(self, bindir: Path, folder: Path) -> None:
        self.bindir = bindir
        self.folder = folder
        self.data = folder / "data"
        self.port = free_port()
        self._names = itertools.count()
        self._user = self._runner()

    def _runner(self) -> list[str]:
        if os.geteuid() != 0:
            return []
        try:
            pwd.getpwnam("postgres")
        except KeyError:
            pytest.skip("PostgreSQL cases: running as root and there is no unprivileged 'postgres' user")
        shutil.chown(self.folder, "postgres")
        return ["runuser", "-u", "postgres", "--"]

    def _run(self, *cmd: str) -> None:
        done = subprocess.run([*self._user, *cmd], capture_output=True, text=True, check=False, cwd="/")
        if done.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)}: {done.stderr.strip() or done.stdout.strip()}")

    def start(self) -> None:
        """initdb, then pg_ctl start (waiting until it accepts connections)."""
        self._run(str(self.bindir / "initdb"), "-D", str(self.data), "-U", USER, "-A", "trust", "-E", "UTF8",
                  "--no-sync", "--no-instructions")
        options = (f"-c listen_addresses=127.0.0.1 -p {self.port} -k {self.folder} -c fsync=off "
                   "-c synchronous_commit=off -c full_page_writes=off -c max_connections=300")
        self._run(str(self.bindir / "pg_ctl"), "-D", str(self.data), "-o", options, "-l",
                  str(self.folder / "log"), "-w", "start")

    def stop(self) -> None:
        """pg_ctl stop (immediate): the data is thrown away."""
        self._run(str(self.bindir / "pg_ctl"), "-D", str(self.data), "-m", "immediate", "stop")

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


@pytest.fixture(scope="session")
def postgres_cluster() -> Iterator[Cluster]:
    """One cluster for the session (skips the PostgreSQL cases, with the reason, when there is none)."""
    bindir = postgres_bin()
    if bindir is None:
        pytest.skip("PostgreSQL cases: no PostgreSQL binaries (apt-get install postgresql; .ci/run does)")
    try:
        import psycopg  # noqa: F401
    except ImportError:
        pytest.skip("PostgreSQL cases: psycopg is not installed (pip install -e '.[test]')")
    folder = Path(tempfile.mkdtemp(prefix="voxevo-pg-"))
    cluster = Cluster(bindir, folder)
    try:
        cluster.start()
        yield cluster
        cluster.stop()
    finally:
        shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(params=["sqlite", "postgresql"])
def backend(request: pytest.FixtureRequest) -> str:
    """Which store a test runs on: each test that asks for it runs on both."""
    return request.param


@pytest.fixture
def new_db(backend: str, tmp_path: Path, request: pytest.FixtureRequest) -> Callable[[str], Path | str]:
    """`new_db(name)`: a fresh database on the test's store: an SQLite file in tmp_path, or a new
    database in the session's PostgreSQL cluster (its URL)."""
    if backend == "sqlite":
        return lambda name="voxevo": tmp_path / f"{name}.sqlite"
    cluster: Cluster = request.getfixturevalue("postgres_cluster")
    return lambda name="voxevo": cluster.new_database()
