"""Queue and store tests on real SQLite and a real PostgreSQL (each test asking for `store` or `new_db` runs
on both, tests/postgres.py): concurrent claims, leases, lost leases, migrations, breeding once,
the statuses against the schema, each part's named queries, re-evaluations judged after the commit."""

from __future__ import annotations

import re
import threading
import time
from pathlib import Path

import pytest

from evolution.population import Individual
from evolution.status import EvalStatus
from server import pg
from server.db import connect, migrate, migration_files, schema_sql
from server.evo import Evolution, load_evolution
from server.orchestrator import Orchestrator
from server.settings import ServerSettings
from server.store import (
    PENDING,
    RENDER_KINDS,
    JobKind,
    JobStatus,
    LeaseLost,
    LeaseRef,
    NewIndividual,
    Outcome,
    RenderStatus,
    RunStatus,
    Store,
)
from server.store.base import PARTS, parse_queries

GOLDEN = Path(__file__).parents[1] / "golden" / "schema.sql"
GOLDENS = {"sqlite": GOLDEN, "postgresql": GOLDEN.with_name("schema.postgresql.sql")}


def _run_with_jobs(store: Store, n: int, max_attempts: int = 3) -> int:
    individuals = [NewIndividual(Individual(i, {"w": [i]}, (), "random", 0, 0)) for i in range(n)]
    return store.create_run("t", {"seed": 1}, 1, 0, individuals, max_attempts)


def test_claims_take_the_costliest_jobs_first_and_unknown_costs_last(new_db):
    s = Store.open(new_db("c"))
    costs = [5.0, None, 50.0, 20.0, 50.0]
    individuals = [NewIndividual(Individual(i, {"w": [i]}, (), "random", 0, 0, cost=c)) for i, c in enumerate(costs)]
    s.create_run("t", {"seed": 1}, 1, 0, individuals, 3)
    order = []
    while claimed := s.claim("w", 2, lease_s=60)[1]:
        order.append({(c.local_id, c.job.cost) for c in claimed})
    assert order == [{(2, 50.0), (4, 50.0)}, {(3, 20.0), (0, 5.0)}, {(1, None)}]


def test_with_several_workers_a_claim_takes_its_share_of_the_work(new_db):
    s = Store.open(new_db("c"))
    costs = [10.0, 10.0, 10.0] + [1.0] * 13  # 43 in all: a share of 21.5 for each of 2 workers
    individuals = [NewIndividual(Individual(i, {"w": [i]}, (), "random", 0, 0, cost=c)) for i, c in enumerate(costs)]
    s.create_run("t", {"seed": 1}, 1, 0, individuals, 3)
    sizes = []
    while claimed := s.claim("w", 4, lease_s=60, workers=2)[1]:
        sizes.append(sum(c.job.cost for c in claimed))
    # the shares of what is left: 20 of 43, 11 of 23, 4 of 12 (the limit), 4 of 8, 2 of 4, 1 of 2, 1 of 1
    assert sizes == [20.0, 11.0, 4.0, 4.0, 2.0, 1.0, 1.0]
    assert [len(s.claim("w", 4, lease_s=60, workers=1)[1])] == [0]
    unknown = [NewIndividual(Individual(i, {"w": [i]}, (), "random", 0, 0)) for i in range(7)]
    s.create_run("u", {"seed": 1}, 1, 0, unknown, 3)
    counts = []
    while claimed := s.claim("w", 8, lease_s=60, workers=3)[1]:
        counts.append(len(claimed))
    assert counts == [3, 2, 1, 1]  # no costs: the count shared, ceil(7 / 3), ceil(4 / 3), ...


def test_migrations_match_golden_schema(new_db, backend):
    conn = connect(new_db("m"))
    latest = migration_files()[-1][0]
    assert migrate(conn) == latest
    assert schema_sql(conn) == GOLDENS[backend].read_text()
    assert migrate(conn) == latest  # applying again is a no-op
    if backend == "sqlite":
        assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert conn.execute("PRAGMA foreign_keys").fetchone()[0] == 1


def test_both_dialects_have_the_same_migrations_tables_columns_and_indexes(tmp_path, postgres_cluster):
    """server/migrations/postgresql mirrors server/migrations: the same numbers, and once migrated the
    same tables with the same columns in the same order, the same named indexes and CHECK values."""
    assert [n for n, _ in pg.migration_files()] == [n for n, _ in migration_files()]
    lite, post = Store.open(tmp_path / "d.sqlite"), Store.open(postgres_cluster.new_database())
    tables = [r[0] for r in lite.conn.execute("SELECT name FROM sqlite_schema WHERE type = 'table' ORDER BY name")]
    lite_columns = {t: [r["name"] for r in lite.conn.execute(f"PRAGMA table_info({t})")] for t in tables}
    post_columns: dict[str, list[str]] = {}
    for table, column in post.conn.execute(
        "SELECT table_name, column_name FROM information_schema.columns WHERE table_schema = current_schema() "
        "AND table_name != 'voxevo_schema' ORDER BY table_name, ordinal_position"
    ).fetchall():
        post_columns.setdefault(table, []).append(column)
    assert lite_columns == post_columns
    lite_indexes = {r[0] for r in lite.conn.execute("SELECT name FROM sqlite_schema WHERE type = 'index' "
                                                    "AND name NOT LIKE 'sqlite_autoindex%'")}
    post_indexes = {r[0] for r in post.conn.execute("SELECT indexname FROM pg_indexes "
                                                    "WHERE schemaname = current_schema()")}
    assert lite_indexes and lite_indexes <= post_indexes
    assert _checks(schema_sql(lite.conn)) == _checks(schema_sql(post.conn))
    lite.close()
    post.close()


def test_a_postgresql_database_of_a_newer_schema_is_refused_and_left_as_it_was(postgres_cluster, capsys):
    from server.db import SchemaVersionError
    from voxevo.cli import main

    url = postgres_cluster.new_database()
    Store.open(url).close()
    conn = connect(url)
    conn.execute("UPDATE voxevo_schema SET version = 99")
    before = schema_sql(conn)
    latest = migration_files()[-1][0]
    with pytest.raises(SchemaVersionError, match=rf"{re.escape(url)}: its schema is version 99, newer than this "
                                                 rf"voxevo's {latest}"):
        Store.open(url)
    assert schema_sql(conn) == before
    assert conn.execute("SELECT version FROM voxevo_schema").fetchone()[0] == 99
    assert main(["serve", "--db", url, "--port", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "version 99, newer than this voxevo's" in err[0]
    conn.close()


def test_a_read_only_postgresql_database_is_refused_in_one_line(postgres_cluster, capsys):
    from server.db import DatabaseFileError
    from voxevo.cli import main

    url = postgres_cluster.new_database()
    Store.open(url).close()
    conn = connect(url)
    conn.execute(f"ALTER DATABASE {url.rsplit('/', 1)[1]} SET default_transaction_read_only = on")
    conn.close()
    pg.pool(url).close_idle()  # the setting holds for new connections: as in a server started now
    with pytest.raises(DatabaseFileError, match=r"the database cannot be written \(the server is read-only"):
        Store.open(url)
    assert main(["serve", "--db", url, "--port", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot be written" in err[0]


@pytest.mark.parametrize(
    ("url", "says"),
    [
        ("postgresql://voxevo@127.0.0.1:1/voxevo", "cannot connect to PostgreSQL"),  # nothing listens
        ("postgresql://voxevo:secret@127.0.0.1:1/voxevo", "cannot connect to PostgreSQL"),
        ("postgresql://voxevo@127.0.0.1:notaport/voxevo", "not a valid PostgreSQL URL"),
    ],
)
def test_a_wrong_or_unreachable_postgresql_url_is_one_line_and_a_nonzero_exit(url, says, capsys):
    from server.db import DatabaseUrlError
    from voxevo.cli import main

    with pytest.raises(DatabaseUrlError, match=says):
        Store.open(url)
    assert main(["serve", "--db", url, "--port", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0] and "secret" not in err[0], err


def test_a_missing_postgresql_database_is_one_line(postgres_cluster, capsys):
    from voxevo.cli import main

    url = postgres_cluster.url("no_such_database")
    assert main(["serve", "--db", url, "--port", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'database "no_such_database" does not exist' in err[0], err


def test_a_database_of_a_newer_schema_is_refused_and_left_as_it_was(tmp_path, capsys):
    from server.db import SchemaVersionError
    from voxevo.cli import main

    path = tmp_path / "newer.sqlite"
    Store.open(path).close()
    conn = connect(path)
    conn.execute("PRAGMA user_version = 99")
    conn.close()
    before = path.read_bytes()
    latest = migration_files()[-1][0]
    with pytest.raises(SchemaVersionError, match=rf"newer\.sqlite: its schema is version 99, newer than this "
                                                 rf"voxevo's {latest}"):
        Store.open(path)
    assert path.read_bytes() == before
    assert main(["serve", "--db", str(path), "--port", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "version 99, newer than this voxevo's" in err[0]


def test_a_database_that_cannot_be_written_is_refused_in_one_line(tmp_path, capsys):
    import os
    import subprocess

    from server.db import DatabaseFileError
    from voxevo.cli import main

    path = tmp_path / "locked.sqlite"
    Store.open(path).close()
    if os.geteuid() == 0:  # root writes through a mode of 0444: make the file immutable instead
        made = subprocess.run(["chattr", "+i", str(path)], capture_output=True, check=False)
        if made.returncode != 0:
            pytest.skip(f"cannot make a read-only file here (chattr: {made.stderr.decode().strip()})")
    else:
        path.chmod(0o444)
    try:
        with pytest.raises(DatabaseFileError, match=r"locked\.sqlite: the database cannot be written"):
            Store.open(path)
        assert main(["serve", "--db", str(path), "--port", "0"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "cannot be written" in err[0]
    finally:
        if os.geteuid() == 0:
            subprocess.run(["chattr", "-i", str(path)], check=False)


def test_two_connections_migrating_a_fresh_database_at_once_both_open_it(new_db, backend):
    """The migration race: each migration reads the version again under the write lock."""
    latest = migration_files()[-1][0]
    for attempt in range(8):
        path = new_db(f"race{attempt}")
        barrier = threading.Barrier(2, timeout=30)  # a thread that fails before it fails the other too
        outcomes: list = []

        def open_it(path=path, barrier=barrier, outcomes=outcomes):
            try:
                conn = connect(path)
            except Exception as exc:
                outcomes.append(exc)
                barrier.abort()
                return
            try:
                barrier.wait()
                outcomes.append(migrate(conn))
            except Exception as exc:  # the race's loser used to fail: "table run already exists"
                outcomes.append(exc)
            finally:
                conn.close()

        threads = [threading.Thread(target=open_it) for _ in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert outcomes == [latest, latest]
        conn = connect(path)
        assert schema_sql(conn) == GOLDENS[backend].read_text()
        conn.close()


def test_two_threads_claiming_never_get_the_same_job(new_db):
    path = new_db("q")
    setup = Store.open(path)
    _run_with_jobs(setup, 400)
    got: dict[str, list[int]] = {"a": [], "b": []}
    start = threading.Barrier(2)

    def claim_all(name: str) -> None:
        s = Store(connect(path))
        start.wait()
        while True:
            _, jobs = s.claim(name, 3, lease_s=60)
            if not jobs:
                return
            got[name].extend(j.job.id for j in jobs)

    threads = [threading.Thread(target=claim_all, args=(n,)) for n in got]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30)
    # which thread wins each claim is up to the scheduler; what must hold is that no job is leased twice
    assert not set(got["a"]) & set(got["b"])
    assert len(got["a"]) + len(got["b"]) == 400


def test_claim_batches_one_run_and_carries_the_payload(store):
    run_a = _run_with_jobs(store, 3)
    _run_with_jobs(store, 3)
    token, jobs = store.claim("w", 10, lease_s=60)
    assert [j.job.run_id for j in jobs] == [run_a] * 3
    assert all(j.job.lease_token == token and j.job.status == "leased" and j.job.attempts == 1 for j in jobs)
    assert jobs[0].genome == {"w": [0]} and '"seed":1' in jobs[0].config_json


def test_expired_leases_requeue_and_never_count_as_failed_attempts(store):
    run_id = _run_with_jobs(store, 1, max_attempts=2)
    for attempt in (1, 2, 3):  # more expiries than max_attempts: an expiry is no evaluation failure
        _, jobs = store.claim("w", 1, lease_s=0.01)
        assert jobs[0].job.attempts == attempt
        time.sleep(0.05)
        assert store.requeue_expired() == []
    job = store.get_job(jobs[0].job.id)
    assert (job.status, job.expiries, job.failures) == ("queued", 3, 0) and "lease expired" in job.error
    assert store.get_individual(job.individual_id).status == "pending"
    assert store.get_run(run_id).status == "running"


def test_requeued_job_goes_to_another_worker(store):
    _run_with_jobs(store, 1)
    _, first = store.claim("slow", 1, lease_s=0.01)
    time.sleep(0.05)
    assert store.requeue_expired() == []
    assert store.get_job(first[0].job.id).status == "queued"
    _, second = store.claim("fast", 1, lease_s=60)
    assert second[0].job.id == first[0].job.id and second[0].job.attempts == 2


def test_lost_lease_cannot_complete_or_fail(store):
    _run_with_jobs(store, 1)
    token_a, jobs = store.claim("a", 1, lease_s=0.01)
    job_id = jobs[0].job.id
    time.sleep(0.05)
    store.requeue_expired()
    token_b, _ = store.claim("b", 1, lease_s=60)
    with pytest.raises(LeaseLost):
        store.complete(job_id, "a", token_a, Outcome("ok", 1.0))
    with pytest.raises(LeaseLost):
        store.fail(job_id, "a", token_a, "boom")
    with pytest.raises(LeaseLost):  # the right worker with a stale token is refused too
        store.complete(job_id, "b", token_a, Outcome("ok", 1.0))
    assert store.get_job(job_id).status == "leased"
    assert store.get_individual(store.get_job(job_id).individual_id).status == "pending"
    store.complete(job_id, "b", token_b, Outcome("ok", 2.0))
    assert store.get_individual(store.get_job(job_id).individual_id).fitness == 2.0


def test_heartbeat_extends_and_release_requeues(store):
    _run_with_jobs(store, 2)
    token, jobs = store.claim("w", 2, lease_s=0.2)
    refs = [LeaseRef(j.job.id, token) for j in jobs]
    before = store.get_job(refs[0].job_id).lease_until
    assert store.heartbeat("w", refs, lease_s=60) == [r.job_id for r in refs]
    assert store.get_job(refs[0].job_id).lease_until > before + 30
    assert store.heartbeat("other", refs, lease_s=60) == []
    assert store.release("w", refs[:1]) == [refs[0].job_id]
    released = store.get_job(refs[0].job_id)
    assert released.status == "queued" and released.attempts == 0


def test_failure_requeues_then_fails_the_individual_with_its_reason(store):
    _run_with_jobs(store, 1, max_attempts=2)
    for _ in range(2):
        token, jobs = store.claim("w", 1, lease_s=60)
        store.fail(jobs[0].job.id, "w", token, "engine exploded")
    ind = store.get_individual(jobs[0].job.individual_id)
    assert ind.status == "failed" and ind.fitness is None and "engine exploded" in ind.error


def test_generation_is_bred_exactly_once_when_results_race(new_db):
    settings = ServerSettings(db=new_db("r"), evolution="server.noop_evolution")
    orch = Orchestrator(settings)
    path = settings.database
    s = Store.open(path)
    run_id = orch.create_run(s, orch.validate({"population": 6, "generations": 3, "reevaluate_best": False}))
    token, jobs = s.claim("w", 6, lease_s=60)
    for j in jobs:
        s.complete(j.job.id, "w", token, Outcome("ok", float(j.local_id)))
    barrier = threading.Barrier(6)

    def advance() -> None:
        conn_store = Store(connect(path))
        barrier.wait()
        orch.advance(conn_store, run_id)

    threads = [threading.Thread(target=advance) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30)
    run = s.get_run(run_id)
    assert run.generation == 1
    assert len(s.candidates(run_id, 1)) == 12  # 6 carried + 6 children, once
    assert len(s.candidates(run_id, 2)) == 0


def test_identical_phenotypes_reuse_one_evaluation(new_db):
    settings = ServerSettings(db=new_db("p"), evolution="server.noop_evolution")
    orch = Orchestrator(settings)
    s = Store.open(settings.database)
    run_id = orch.create_run(
        s, orch.validate({"population": 3, "generations": 1, "clone_rate": 1.0, "reevaluate_best": False})
    )
    token, jobs = s.claim("w", 10, lease_s=60)
    for j in jobs:
        s.complete(j.job.id, "w", token, Outcome("ok", 1.0 + j.local_id))
    orch.advance(s, run_id)
    children = [c.individual for c in s.candidates(run_id, 1) if c.individual.born == 1]
    assert len(children) == 3
    assert all(c.status == "ok" and c.reused_from is not None for c in children)
    assert s.claim("w", 10, lease_s=60)[1] == []  # nothing queued for clones
    assert s.get_run(run_id).status == "done"


def test_noop_evolution_resolves():
    evo = load_evolution("server.noop_evolution")
    assert isinstance(evo, Evolution) and evo.decode(evo.load_run_config({}), {"w": [0.0]}) is None


def _checks(schema: str) -> dict[tuple[str, str], list[str]]:
    """{(table, column): the values its CHECK (column IN (...)) allows, in order}."""
    found = {}
    for table, body in re.findall(r"CREATE TABLE (\w+) \((.*?)\n\);", schema, flags=re.DOTALL):
        for column, values in re.findall(r"CHECK \((\w+) IN \(([^)]*)\)\)", body):
            found[(table, column)] = re.findall(r"'(\w+)'", values)
        for column, values in re.findall(r"CHECK \(\((\w+) = ANY \(ARRAY\[([^\]]*)\]", body):  # PostgreSQL's
            found[(table, column)] = re.findall(r"'(\w+)'", values)
    return found


def test_status_enums_are_the_values_the_schema_allows(store):
    assert _checks(schema_sql(store.conn)) == {
        ("run", "status"): list(RunStatus),
        ("individual", "status"): [PENDING, *EvalStatus],
        ("job", "kind"): list(JobKind),
        ("job", "status"): list(JobStatus),
        ("video", "status"): list(RenderStatus),
        ("trajectory", "status"): list(RenderStatus),
    }


def test_each_part_runs_only_its_own_named_queries_and_every_query_is_run():
    folder = Path(__file__).parents[2] / "server" / "store"
    defined = {part: set(parse_queries((folder / f"{part}.sql").read_text())) for part in PARTS}
    runner = r'self\._(?:one|all|scalar|exec|row)\(\s*'
    used_anywhere: set[str] = set()
    for part in PARTS:
        source = (folder / f"{part}.py").read_text()
        used = set(re.findall(runner + r'"(\w+)"', source))
        for template in re.findall(runner + r'f"([\w{}]+)"', source):  # a render kind's queries
            used |= {template.replace("{kind}", kind) for kind in RENDER_KINDS}
        assert used <= defined[part], f"{part}.py runs queries of another part: {used - defined[part]}"
        used_anywhere |= used
    assert used_anywhere == set().union(*defined.values())
    assert sum(map(len, defined.values())) == len(set().union(*defined.values()))  # each name once


def test_reevaluations_are_judged_after_the_commit_and_after_a_restart(new_db):
    settings = ServerSettings(db=new_db("j"), evolution="server.noop_evolution")
    orch = Orchestrator(settings)
    s = Store.open(settings.database)
    run_id = orch.create_run(s, orch.validate({"population": 3, "generations": 1, "reevaluate_best": True}))
    token, jobs = s.claim("w", 10, lease_s=60)
    for j in jobs:
        s.complete(j.job.id, "w", token, Outcome("ok", 1.0 + j.local_id))
    orch.advance(s, run_id)
    token, checks = s.claim("w", 10, lease_s=60)  # each of the 3 raised the best: 3 re-evaluations
    assert [c.job.kind for c in checks] == [JobKind.ROBUSTNESS] * 3
    first = s.complete(checks[0].job.id, "w", token, Outcome("ok", 5.0))  # 1.0 at full dt: fragile
    stored = s.get_individual(first.individual_id)
    assert (stored.fitness_half, stored.fragile) == (5.0, None)  # stored, not judged inside the commit
    (check,) = s.unjudged([first.id])
    assert (check.individual_id, check.full, check.half) == (first.individual_id, 1.0, 5.0)
    orch.after_reports(s, [first])
    assert s.get_individual(first.individual_id).fragile is True and s.unjudged([first.id]) == []
    rest = [s.complete(c.job.id, "w", token, Outcome("ok", 1.0 + c.local_id)) for c in checks[1:]]
    assert len(s.unjudged_in_run(run_id)) == 2  # the server stops before judging them
    Orchestrator(settings).resume(Store(connect(settings.database)))
    assert [s.get_individual(job.individual_id).fragile for job in rest] == [False, False]
    assert s.progress(run_id).fragile == 1


def test_a_postgresql_outage_answers_503_and_the_server_carries_on_once_it_is_back(tmp_path):
    from fastapi.testclient import TestClient
    from server_helpers import settings_for

    from server.app import create_app
    from voxevo.tools.pgcluster import ClusterUnavailable, ThrowawayCluster

    try:
        cluster = ThrowawayCluster().start()  # a cluster of its own: this test stops it
    except ClusterUnavailable as exc:
        pytest.skip(f"PostgreSQL cases: {exc}")
    try:
        settings = settings_for(tmp_path, db=cluster.new_database(), full_retry_after_s=3)
        with TestClient(create_app(settings)) as c:
            run = {"config": {"population": 2, "generations": 0, "reevaluate_best": False}}
            assert c.post("/runs", json=run).status_code == 201
            cluster.pause()
            answer = c.post("/jobs/claim", json={"worker_id": "w"})
            assert answer.status_code == 503 and answer.headers["retry-after"] == "3", answer.text
            assert answer.json()["detail"].startswith("database: PostgreSQL cannot be reached now (")
            assert c.get("/runs/1").status_code == 503
            cluster.resume()
            answer = c.post("/jobs/claim", json={"worker_id": "w", "limit": 2})  # the dead connections are gone
            assert answer.status_code == 200 and len(answer.json()["data"]) == 2
    finally:
        cluster.stop()


def test_eight_workers_claiming_and_reporting_at_once_do_each_job_once(new_db):
    """Claims beside each other (PostgreSQL: FOR UPDATE SKIP LOCKED under a shared lock) and reports
    beside them: no job leased twice, every result accepted once."""
    path = new_db("eight")
    setup = Store.open(path)
    run_id = _run_with_jobs(setup, 300)
    claimed: list[list[int]] = [[] for _ in range(8)]
    refused: list[str] = []
    start = threading.Barrier(8)

    def work(i: int) -> None:
        s = Store(connect(path))
        start.wait()
        while True:
            token, jobs = s.claim(f"w{i}", 3, lease_s=60, workers=8)
            if not jobs:
                break
            claimed[i].extend(j.job.id for j in jobs)
            items = [(LeaseRef(j.job.id, token), Outcome("ok", float(j.local_id))) for j in jobs]
            refused.extend(r for _, r, _ in s.report_many(f"w{i}", items) if r is not None)
        s.close()

    threads = [threading.Thread(target=work, args=(i,)) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    ids = [job_id for c in claimed for job_id in c]
    assert sorted(ids) == sorted(set(ids)) and len(ids) == 300 and refused == []
    assert setup.progress(run_id).individuals == {"ok": 300}
    assert setup.progress(run_id).jobs == {"done": 300}
    setup.close()


def test_a_database_url_that_is_not_postgresql_is_one_line(monkeypatch, tmp_path, capsys):
    from voxevo.cli import main

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("VOXEVO_DATABASE_URL", "garbage")
    assert main(["serve", "--port", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "VOXEVO_DATABASE_URL 'garbage'" in err[0] and "postgresql://" in err[0], err
    assert list(tmp_path.iterdir()) == []  # no SQLite file named after it
