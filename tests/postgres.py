"""A throwaway PostgreSQL cluster for the tests that run on both stores (a pytest plugin: tests/conftest.py).

One cluster per test session (per xdist worker) from Debian's binaries, the `postgresql` package that
.ci/run installs (voxevo/tools/pgcluster.py: initdb into a temporary folder, a free loopback port, the
unprivileged `postgres` user under root); each test gets a database of its own, and the cluster is
stopped and its folder removed at the end. Nothing is mocked: where no cluster can be made, the
PostgreSQL cases are skipped with the reason.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from voxevo.tools.pgcluster import ClusterUnavailable, ThrowawayCluster


@pytest.fixture(scope="session")
def postgres_cluster() -> Iterator[ThrowawayCluster]:
    """One cluster for the session (skips the PostgreSQL cases, with the reason, when there is none)."""
    try:
        import psycopg  # noqa: F401
    except ImportError:
        pytest.skip("PostgreSQL cases: psycopg is not installed (pip install -e '.[test]')")
    try:
        cluster = ThrowawayCluster()
    except ClusterUnavailable as exc:
        pytest.skip(f"PostgreSQL cases: {exc}; .ci/run installs Debian's postgresql")
    try:
        cluster.start()
        yield cluster
    finally:
        cluster.stop()


@pytest.fixture(params=["sqlite", "postgresql"])
def backend(request: pytest.FixtureRequest) -> str:
    """Which store a test runs on: each test that asks for it runs on both."""
    return request.param


@pytest.fixture
def new_db(backend: str, tmp_path: Path, request: pytest.FixtureRequest) -> Callable[..., Path | str]:
    """`new_db(name)`: a fresh database on the test's store: an SQLite file `<name>.sqlite` in tmp_path,
    or a new database in the session's PostgreSQL cluster (its URL)."""
    if backend == "sqlite":
        return lambda name="voxevo": tmp_path / f"{name}.sqlite"
    cluster: ThrowawayCluster = request.getfixturevalue("postgres_cluster")
    return lambda name="voxevo": cluster.new_database()
