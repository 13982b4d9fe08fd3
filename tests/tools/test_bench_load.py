"""`voxevo bench-queue --workers N`: lightweight workers against one real server, on both stores."""

from __future__ import annotations

import pytest

from voxevo.cli import main
from voxevo.tools.bench_load import run_load


def test_a_small_load_run_carries_every_job_once_and_measures_the_server(new_db, backend):
    result = run_load(str(new_db("load")), backend, workers=6, fake_eval_s=0.01, batch=2, jobs=60)
    assert (result.failed_requests, result.lost, result.doubled) == (0, 0, 0)
    assert result.jobs == 60 and result.jobs_per_s > 0 and result.claims >= 30
    assert 0 < result.claim_p50_ms <= result.claim_p99_ms
    assert result.server_cpu_s > 0 and result.server_rss_mb > 20
    assert "0 failed requests, 0 lost, 0 doubled" in result.line()


def test_bad_worker_counts_are_refused(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["bench-queue", "--workers", "0"])
    assert exit_.value.code == 2
    assert "worker counts of 1 or more" in capsys.readouterr().err
