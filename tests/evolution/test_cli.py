"""Tests `voxevo evolve` registration and a local run through the CLI with a fake evaluator."""

from __future__ import annotations

import argparse
import json

import pytest
from evo_helpers import fake_evaluate

import evolution.evaluate
from evolution.cli import add_commands


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="voxevo")
    add_commands(parser.add_subparsers(dest="command"))
    return parser


def test_evolve_local_prints_a_line_per_generation(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(evolution.evaluate, "evaluate_batch", fake_evaluate)
    cfg = tmp_path / "run.yaml"
    cfg.write_text("grid: {x: 4, y: 4, z: 4}\npopulation: 4\ngenerations: 9\n")
    args = _parser().parse_args(["evolve", str(cfg), "--local", "--generations", "2", "--out",
                                 str(tmp_path / "out")])
    assert args.func(args) == 0
    out = capsys.readouterr().out.splitlines()
    gens = [line for line in out if " gen " in line]
    assert len(gens) == 3 and "gen 2/2" in gens[-1] and "evals" in gens[-1] and "best" in gens[-1]
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["generations"] == 3


def test_evolve_without_local_or_with_a_bad_config_is_a_user_error(tmp_path):
    from voxevo.cli import CliError

    args = _parser().parse_args(["evolve", "x.yaml"])
    with pytest.raises(CliError, match="--local"):
        args.func(args)
    bad = tmp_path / "bad.yaml"
    bad.write_text("population: -1\n")
    args = _parser().parse_args(["evolve", str(bad), "--local"])
    with pytest.raises(CliError, match="population"):
        args.func(args)


def test_evolve_local_applies_the_service_limits_unless_told_not_to(tmp_path, monkeypatch, capsys):
    from voxevo.cli import CliError

    monkeypatch.setattr(evolution.evaluate, "evaluate_batch", fake_evaluate)
    cfg = tmp_path / "long.yaml"  # 200,000 trace samples per evaluation: over RunLimits.samples
    cfg.write_text("grid: {x: 4, y: 4, z: 4}\npopulation: 4\ngenerations: 0\ntask: {sim_time: 1.0, "
                   "settle_time: 0.1, record_every: 0.000005}\n")
    args = _parser().parse_args(["evolve", str(cfg), "--local"])
    with pytest.raises(CliError, match=r"task.record_every: .* 200000 trace samples is over the limit "
                                       r"100000.*--no-limits"):
        args.func(args)
    args = _parser().parse_args(["evolve", str(cfg), "--local", "--no-limits"])
    assert args.func(args) == 0
    assert "done: 4 evaluations" in capsys.readouterr().out
