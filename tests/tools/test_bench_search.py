"""Tests of `voxevo bench search`: the methods, the equal budget, the records and the figures."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tests.evolution.evo_helpers import fake_evaluate
from voxevo.cli import main
from voxevo.commands.common import CliError
from voxevo.tools import bench_search as bs

BASE = """\
name: tiny
seed: 1
grid: {x: 4, y: 4, z: 4}
population: 5
objectives: [fitness, age]
task: {sim_time: 0.5, settle_time: 0.1}
"""


@pytest.fixture()
def base(tmp_path: Path) -> Path:
    path = tmp_path / "base.yaml"
    path.write_text(BASE)
    return path


def test_methods_are_changes_of_the_base_or_files_that_share_its_task(base: Path, tmp_path: Path):
    other = tmp_path / "mine.yaml"
    other.write_text(BASE.replace("population: 5", "population: 7"))
    methods = bs.parse_methods(base, f"afpo,random,direct,{other}")
    assert [m.label for m in methods] == ["afpo", "random", "direct", "mine"]
    by = {m.label: m.config for m in methods}
    assert by["random"]["algorithm"] == "random" and by["random"]["encoding"] == "cppn"
    assert by["direct"]["encoding"] == "direct" and by["direct"]["algorithm"] == "afpo"
    assert by["mine"]["population"] == 7
    # the record key follows the config as written, so a default RunConfig gains later keeps records
    assert "encoding" not in methods[0].source and methods[2].source["encoding"] == "direct"


def test_bad_methods_are_refused_naming_the_problem(base: Path, tmp_path: Path):
    with pytest.raises(CliError, match="'walk' is neither a method"):
        bs.parse_methods(base, "afpo,walk")
    moved = tmp_path / "moved.yaml"
    moved.write_text(BASE.replace("sim_time: 0.5", "sim_time: 0.8"))
    with pytest.raises(CliError, match="its task differs"):
        bs.parse_methods(base, f"afpo,{moved}")
    with pytest.raises(CliError, match="appears twice"):
        bs.parse_methods(base, "random,random")


def test_a_run_spends_exactly_its_budget_of_distinct_bodies(base: Path):
    method = bs.parse_methods(base, "random")[0]
    rec = bs.run_method(method, seed=2, budget=13, evaluate=fake_evaluate)
    assert rec["fresh"] == 13 and len(rec["curve"]) == 13
    curve = [c for c in rec["curve"] if c is not None]
    assert curve == sorted(curve) and rec["best"] == pytest.approx(curve[-1], abs=1e-6)
    champ = rec["champion"]
    assert champ["fitness"] == pytest.approx(rec["best"])
    # the champion's body, decoded again, is the one the record describes
    from evolution.config import load_run_config
    from evolution.decode import decode

    cfg = load_run_config(bs.run_config(method, 2, 13))
    body = decode(cfg, champ["genome"])
    counts = np.bincount(body.grid.ravel(), minlength=5)
    assert [champ["n_soft"], champ["n_stiff"], champ["n_muscle_pos"], champ["n_muscle_neg"]] == counts[1:].tolist()
    assert champ["fill"] == pytest.approx(body.n_voxels / 64)
    # the fake scores the same at half the step, so nothing is fragile
    assert champ["fitness_half"] == pytest.approx(champ["fitness"]) and not champ["fragile"]
    # the same seed gives the same record
    again = bs.run_method(method, seed=2, budget=13, evaluate=fake_evaluate)
    assert again["curve"] == rec["curve"] and again["champion"]["id"] == champ["id"]


def test_the_fresh_evaluations_are_the_first_of_each_body_in_id_order(base: Path):
    from evolution.config import load_run_config
    from evolution.loop import run_local

    method = bs.parse_methods(base, "afpo")[0]
    cfg = load_run_config(bs.run_config(method, 4, 30))
    run = run_local(cfg, evaluate=fake_evaluate)
    fresh = bs.fresh_evaluations(list(run.individuals.values()))
    keys = [e.individual.phenotype_key for e in fresh]
    assert len(set(keys)) == len(keys) == run.distinct
    first = {}
    for e in sorted(run.individuals.values(), key=lambda e: e.id):
        first.setdefault(e.individual.phenotype_key, e.id)
    assert [e.id for e in fresh] == sorted(first.values())


def _record(label: str, seed: int, best: float, fill: float = 1.0) -> dict:
    body = {"n_voxels": 8, "n_soft": 1, "n_stiff": 2, "n_muscle_pos": 3, "n_muscle_neg": 2}
    return {"label": label, "seed": seed, "best": best, "curve": [best / 2, best], "wall_s": 1.0,
            "champion": {**body, "fill": fill, "fragile": False, "fitness_half": best, "fitness": best}}


def test_summary_counts_wins_per_seed_and_the_ratio_of_means(base: Path):
    methods = bs.parse_methods(base, "afpo,random")
    records = {"afpo": {s: _record("afpo", s, b) for s, b in zip((1, 2, 3), (3.0, 1.0, 5.0), strict=True)},
               "random": {s: _record("random", s, b, 0.5) for s, b in zip((1, 2, 3), (2.0, 2.0, 2.0),
                                                                          strict=True)}}
    summary = bs.summarise(methods, records, [1, 2, 3], "random")
    afpo, rnd = summary["methods"]
    assert afpo["wins"] == 2 and rnd["wins"] is None
    assert afpo["ratio"] == pytest.approx(3.0 / 2.0) and afpo["full_lattice"] == 3 and rnd["full_lattice"] == 0
    assert afpo["sd"] == pytest.approx(2.0)
    assert 0.0 < afpo["p_greater"] < 1.0
    text = bs.format_summary(summary, 2)
    assert "2/3" in text and "1.50" in text


def test_rank_test_is_small_when_every_value_is_larger():
    assert bs.rank_test([5, 6, 7, 8, 9], [1, 2, 3, 4, 4.5]) == pytest.approx(1 / 252)  # 1 / C(10, 5)
    assert bs.rank_test([1, 2, 3, 4, 4.5], [5, 6, 7, 8, 9]) == pytest.approx(1.0)


def test_the_command_runs_resumes_and_refuses_a_budget_below_a_generation(base: Path, tmp_path: Path,
                                                                          monkeypatch, capsys):
    import evolution.evaluate

    monkeypatch.setattr(evolution.evaluate, "evaluate_batch", fake_evaluate)
    out = tmp_path / "out"
    args = ["bench", "search", str(base), "--methods", "afpo,random", "--seeds", "2", "--evaluations", "10",
            "--jobs", "1", "--threads", "1", "--out", str(out)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "afpo" in text and "random" in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["budget"] == 10 and [r["label"] for r in summary["methods"]] == ["afpo", "random"]
    assert (out / "curves.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "champions.png").read_bytes()[:4] == b"\x89PNG"
    stamp = (out / "afpo-seed1.json").stat().st_mtime_ns
    assert main(args) == 0  # every record kept: nothing runs again
    assert (out / "afpo-seed1.json").stat().st_mtime_ns == stamp
    capsys.readouterr()
    assert main([*args[:7], "--evaluations", "4", *args[9:]]) == 2
    assert "--evaluations: 4 is below one generation of afpo (population 5)" in capsys.readouterr().err


def test_a_larger_budget_serves_a_smaller_one_as_a_run_stopped_there(base: Path, tmp_path: Path):
    method = bs.parse_methods(base, "afpo")[0]
    long = bs.run_method(method, seed=5, budget=24, evaluate=fake_evaluate)
    short = bs.run_method(method, seed=5, budget=9, evaluate=fake_evaluate)
    out = tmp_path / "records"
    out.mkdir()
    (out / "afpo-seed5.json").write_text(json.dumps(long))
    cut = bs.stored_record(out, method, 5, 9)
    assert cut is not None and cut["curve"] == short["curve"] and cut["best"] == short["best"]
    for key in ("id", "n_voxels", "n_soft", "n_stiff", "n_muscle_pos", "n_muscle_neg"):
        assert cut["champion"][key] == short["champion"][key]
    assert cut["champion"]["fill"] == pytest.approx(short["champion"]["fill"])
    assert bs.stored_record(out, method, 5, 25) is None  # a larger budget than the record's runs again
    assert bs.stored_record(out, method, 6, 9) is None  # another seed too


def test_prior_statistics_count_the_random_bodies(base: Path, tmp_path: Path, capsys):
    full = tmp_path / "full.yaml"
    full.write_text(BASE + "decoder: {min_fill: 1.0, min_muscle: 0.1}\n")
    st = bs.prior_statistics(full, draws=12, seed=1)
    assert st["full_lattice"] == 1.0 and st["mean_fill"] == 1.0  # only full bodies are valid here
    st = bs.prior_statistics(base, draws=40, seed=1)
    assert 1 <= st["distinct"] <= 40 and st["commonest_two"] >= 2 / 40
    assert st["both_muscles"] + st["one_material"] <= 1.0
    assert st == bs.prior_statistics(base, draws=40, seed=1)  # seeded
    assert main(["bench", "prior", str(base), "--draws", "0"]) == 2
    assert "--draws: 0" in capsys.readouterr().err


def test_a_map_elites_record_keeps_its_archive(base: Path):
    method = bs.parse_methods(base, "map_elites")[0]
    rec = bs.run_method(method, seed=3, budget=20, evaluate=fake_evaluate)
    archive = rec["archive"]
    assert archive["descriptors"] == ["fill", "muscle_fraction"] and archive["elites"]
    cells = [e["cell"] for e in archive["elites"]]
    assert len(set(cells)) == len(cells)  # one elite per cell
    assert archive["coverage"] == pytest.approx(len(cells) / 100)
    assert archive["qd_score"] == pytest.approx(sum(e["fitness"] for e in archive["elites"]))
    # the fittest body found is an elite (nothing beats it in its cell); the archive's last generation
    # may go past the budget, so its best is at least the record's
    assert max(e["fitness"] for e in archive["elites"]) >= rec["best"]
    summary = bs.summarise([method], {"map_elites": {3: rec}}, [3], "map_elites")
    figures = summary["methods"][0]["archives"][0]
    fills = [e["fill"] for e in archive["elites"]]
    assert figures["seed"] == 3 and figures["min_fill"] == min(fills) and figures["under_half"] == sum(
        f < 0.5 for f in fills)
    assert "archive of seed 3" in bs.format_summary(summary, 20)
    assert bs.truncated_record(rec, 10)["archive"] is None  # measured only at the record's own budget


def test_report_only_runs_nothing_and_compares_the_seeds_each_method_has(base: Path, tmp_path: Path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    afpo, rnd = bs.parse_methods(base, "afpo,random")
    for m, seed, best in ((afpo, 1, 3.0), (afpo, 3, 1.0), (rnd, 1, 2.0), (rnd, 2, 9.0), (rnd, 3, 2.0)):
        rec = _record(m.label, seed, best) | {"key": bs.record_key(m, seed), "budget": 10, "fresh": 10,
                                              "generations": 2, "cells": 64, "improvements": []}
        (out / f"{m.label}-seed{seed}.json").write_text(json.dumps(rec))
    assert main(["bench", "search", str(base), "--methods", "afpo,random", "--seeds", "3", "--evaluations", "10",
                 "--out", str(out), "--report-only"]) == 0
    captured = capsys.readouterr()
    assert "1 runs not yet recorded" in captured.err and "afpo seed 2" in captured.err
    afpo_row = json.loads((out / "summary.json").read_text())["methods"][0]
    assert afpo_row["seeds"] == [1, 3] and afpo_row["wins"] == 1  # seed 1 won (3 > 2), seed 3 lost (1 < 2)


def test_seeds_are_a_count_or_a_list():
    assert bs.parse_seeds("3") == [1, 2, 3]
    assert bs.parse_seeds("4-5") == [4, 5] and bs.parse_seeds("1,3,2-3") == [1, 3, 2]
    for bad in ("0", "5-4", "x", ","):
        with pytest.raises(CliError, match="--seeds"):
            bs.parse_seeds(bad)


def test_a_body_picture_shows_the_body_in_its_materials_colours(base: Path):
    from evolution.config import load_run_config
    from evolution.direct import DirectGenome

    cfg = load_run_config(bs.parse_methods(base, "direct")[0].config)
    grid = np.zeros((4, 4, 4), dtype=np.int8)
    grid[:, :, 0] = 3  # a slab of muscle+ (red in the default palette)
    picture = bs.body_picture(cfg, DirectGenome(grid).to_dict(), size=120)
    assert picture.shape == (120, 120, 3)
    red = (picture[..., 0] > 150) & (picture[..., 1] < 90) & (picture[..., 2] < 90)
    assert red.sum() > 300  # the slab is drawn, in its material's colour
    grid[:, :, 0] = 4  # the same slab of muscle- (green): no red left
    picture = bs.body_picture(cfg, DirectGenome(grid).to_dict(), size=120)
    assert ((picture[..., 0] > 150) & (picture[..., 1] < 90) & (picture[..., 2] < 90)).sum() == 0
