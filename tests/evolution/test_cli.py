"""Tests `voxevo evolve` registration and a local run through the CLI with a fake evaluator."""

from __future__ import annotations

import argparse

import pytest
from evo_helpers import fake_evaluate

import evolution.evaluate
from voxevo.commands.evolve import add_commands


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="voxevo")
    add_commands(parser.add_subparsers(dest="command"))
    return parser


def test_evolve_stores_the_run_in_the_service_store_and_says_how_to_serve_it(tmp_path, monkeypatch, capsys):
    from server.store import Store

    monkeypatch.setattr(evolution.evaluate, "evaluate_batch", fake_evaluate)
    cfg = tmp_path / "run.yaml"
    cfg.write_text("grid: {x: 4, y: 4, z: 4}\npopulation: 4\nnewcomers: 1\ngenerations: 9\n")
    db = tmp_path / "runs" / "local.sqlite"
    args = _parser().parse_args(["evolve", str(cfg), "--generations", "2", "--out", str(db)])  # no --local
    assert args.func(args) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    bars = [line for line in lines if line.startswith("[") and "generation " in line]
    # the total is fixed from the start: 4 + 2 generations x (4 children + 1 newcomer)
    assert bars and all("/14  " in line for line in bars), bars
    assert "generation 2/2" in bars[-1] and "evaluations 14/14" in bars[-1]
    assert "run 1: done" in out and f"voxevo serve --db {db}" in out
    store = Store.open(db)
    try:
        run = store.get_run(1)
        assert run.status == "done" and run.generation == 2
        best = store.best(1, 100)
        assert len(best) == 14 == len({b.local_id for b in best})
        assert run.best_individual_id == best[0].id and f"{best[0].id:<7}" in out  # the table's ids are the API's
    finally:
        store.close()
    assert main_table_ids(out)[0] == best[0].id


def main_table_ids(out: str) -> list[int]:
    """The ids column of the best-designs table `evolve` prints."""
    lines = out.splitlines()
    start = next(k for k, line in enumerate(lines) if line.startswith("rank  id"))
    ids = []
    for line in lines[start + 1:]:
        if not line.strip() or not line.split()[0].isdigit():
            break
        ids.append(int(line.split()[1]))
    return ids


def test_evolve_with_a_bad_config_or_database_is_a_user_error(tmp_path):
    from voxevo.cli import CliError

    bad = tmp_path / "bad.yaml"
    bad.write_text("population: -1\n")
    args = _parser().parse_args(["evolve", str(bad)])
    with pytest.raises(CliError, match="population"):
        args.func(args)
    good = tmp_path / "good.yaml"
    good.write_text("grid: {x: 4, y: 4, z: 4}\npopulation: 2\ngenerations: 0\n")
    not_db = tmp_path / "notes.txt"
    not_db.write_text("not a database\n")
    for out in (tmp_path, not_db):  # the old `--out DIR`, and a file that is not SQLite
        args = _parser().parse_args(["evolve", str(good), "--out", str(out)])
        with pytest.raises(CliError, match=str(out)):
            args.func(args)


def test_evolve_local_applies_the_service_limits_unless_told_not_to(tmp_path, monkeypatch, capsys):
    from voxevo.cli import CliError

    monkeypatch.setattr(evolution.evaluate, "evaluate_batch", fake_evaluate)
    cfg = tmp_path / "long.yaml"  # 200,000 trace samples per evaluation: over RunLimits.samples
    cfg.write_text("grid: {x: 4, y: 4, z: 4}\npopulation: 4\ngenerations: 0\ntask: {sim_time: 1.0, "
                   "settle_time: 0.1, record_every: 0.000005}\n")
    db = str(tmp_path / "limits.sqlite")
    args = _parser().parse_args(["evolve", str(cfg), "--local", "--out", db])
    with pytest.raises(CliError, match=r"task.record_every: .* 200000 trace samples is over the limit "
                                       r"100000.*--no-limits"):
        args.func(args)
    args = _parser().parse_args(["evolve", str(cfg), "--local", "--no-limits", "--out", db])
    assert args.func(args) == 0
    assert "evaluations 4/4" in capsys.readouterr().out
