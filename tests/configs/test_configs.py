"""Tests that every shipped run config loads and that bad configs name the field and file."""

from __future__ import annotations

from pathlib import Path

import pytest

from evolution.config import ConfigError, RunConfig, load_run_config

CONFIGS = sorted((Path(__file__).resolve().parents[2] / "configs").glob("*.yaml"))


def test_there_are_shipped_configs():
    assert {p.name for p in CONFIGS} >= {"quickstart.yaml", "evosoro_walker.yaml"}


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_each_shipped_config_loads(path):
    cfg = load_run_config(path)
    assert isinstance(cfg, RunConfig)
    assert load_run_config(cfg.model_dump(mode="json")) == cfg  # the stored effective config round-trips
    assert load_run_config(str(path)) == cfg


def test_evosoro_walker_is_the_reference_setup():
    cfg = load_run_config(next(p for p in CONFIGS if p.name == "evosoro_walker.yaml"))
    assert cfg.grid.shape == (6, 6, 6) and cfg.algorithm == "afpo"
    assert (cfg.population, cfg.newcomers) == (15, 1)
    assert (cfg.task.sim_time, cfg.task.settle_time, cfg.task.frequency) == (5.0, 1.0, 4.0)
    assert cfg.palette.stiff.youngs_modulus == 5e8 and cfg.palette.muscle_neg.cte == -0.01
    assert (cfg.decoder.min_fill, cfg.decoder.min_muscle, cfg.mutation.max_attempts) == (0.3, 0.1, 1500)


def test_errors_name_the_file_and_field_path(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("task:\n  sim_time: 0\npopulation: 4\nbogus: 1\n")
    with pytest.raises(ConfigError) as info:
        load_run_config(bad)
    msg = str(info.value)
    assert str(bad) in msg
    assert "task.sim_time: Input should be greater than 0" in msg
    assert "bogus: unknown field (the fields here: name, seed, grid," in msg
    assert len(info.value.errors) == 2


@pytest.mark.parametrize(
    ("data", "fragment"),
    [
        ({"population": 0}, "population: Input should be greater than 0"),
        ({"algorithm": "cmaes"}, "algorithm: Input should be"),
        ({"grid": {"x": 4, "w": 1}}, "grid.w: unknown field (the fields here: x, y, z)"),
        ({"populaton": 4}, "populaton: unknown field, did you mean 'population'?"),
        ({"task": {"sim_tme": 4}}, "task.sim_tme: unknown field, did you mean 'sim_time'?"),
        ({"palette": {"soft": {"name": "s", "youngs_modul": 1e6}}}, "palette.soft.youngs_modul: unknown field, "
                                                                     "did you mean 'youngs_modulus'?"),
        ({"map_elites": {"bin": [4, 4]}}, "map_elites.bin: unknown field, did you mean 'bins'?"),
        ({"objectives": ["age", "fitness"]}, "the first objective must be 'fitness'"),
        ({"algorithm": "afpo", "objectives": ["fitness"]}, "AFPO needs 'age'"),
        ({"task": {"sim_time": 1.0, "settle_time": 1.0}}, "task: settle_time (1.0) must be less than"),
        ({"palette": {"soft": {"name": "s", "poissons_ratio": 0.5}}}, "palette.soft.poissons_ratio"),
        ({"cppn": {"hidden_activations": ["tanh"]}}, "cppn.hidden_activations.0"),
        ({"task": {"sim_time": float("inf")}}, "task.sim_time: Input should be a finite number"),
        ({"palette": {"soft": {"name": "s", "cte": float("nan")}}}, "palette.soft.cte: Input should be"),
        ({"seed": 2**63}, "seed: Input should be less than or equal to 9223372036854775807"),
    ],
)
def test_bad_fields_are_reported(data, fragment):
    with pytest.raises(ConfigError, match=None) as info:
        load_run_config(data)
    assert fragment in str(info.value)


def test_yaml_text_and_broken_yaml():
    assert load_run_config("population: 3\nname: t\n").population == 3
    with pytest.raises(ConfigError, match="invalid YAML"):
        load_run_config("population: [3\n")
    with pytest.raises(ConfigError, match="must be a mapping"):
        load_run_config("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="cannot read"):
        load_run_config(Path("/nonexistent/run.yaml"))


def test_config_is_frozen():
    cfg = load_run_config({})
    with pytest.raises(Exception, match="frozen"):
        cfg.population = 3  # type: ignore[misc]
