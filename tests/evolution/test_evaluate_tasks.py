"""Tests task scenes and fitness, and evaluate_batch against a fake batch simulator."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest
from evo_helpers import small_config

from evolution.decode import decode
from evolution.evaluate import evaluate_batch, is_fragile, relative_change
from evolution.loop import initial_population
from evolution.operators import base_genome
from evolution.tasks import build_scene, directed_fitness, jumping_fitness, locomotion_fitness


@dataclass
class FakeTrace:
    t: list
    com: list


@dataclass
class FakeResult:
    status: str
    trace: FakeTrace
    time: float
    dt: float
    steps: int = 10
    wall_seconds: float = 0.01
    reason: str | None = None


@dataclass
class FakeBatch:
    """Moves each robot's COM along +x at n_voxels mm/s after 0.1 s, scaled by dt_frac; records calls."""

    calls: list = field(default_factory=list)
    diverge_above: int = 10**9

    def __call__(self, scenes, time, record_every):
        self.calls.append(scenes)
        out = []
        for s in scenes:
            s.validate()
            t = np.arange(0.0, time + 1e-12, record_every)
            x = np.maximum(t - 0.1, 0.0) * 1e-3 * s.n_voxels * s.dt_frac
            com = np.stack([x, np.zeros_like(t), 0.02 + 0.001 * np.sin(t)], axis=1)
            status = "diverged" if s.n_voxels > self.diverge_above else "ok"
            out.append(FakeResult(status, FakeTrace(t.tolist(), com.tolist()), float(t[-1]), 1e-4,
                                  reason="voxel speed exceeded" if status != "ok" else None))
        return out


def test_scene_carries_the_task_environment():
    cfg = small_config(task={"sim_time": 2.0, "settle_time": 0.5, "frequency": 4.0, "amplitude": 14.0})
    grid = np.zeros((4, 4, 4), dtype=np.int8)
    grid[:, :, 0] = [1, 2, 3, 4]
    scene = build_scene(cfg, grid, dt_scale=0.5).validate()
    assert scene.floor and scene.gravity == pytest.approx(9.81) and scene.voxel_size == 0.01
    assert scene.actuation.period == pytest.approx(0.25) and scene.actuation.amplitude == 14.0
    assert scene.actuation.start_time == 0.5
    assert scene.dt_frac == pytest.approx(0.45)
    soft, stiff, mpos, mneg = scene.materials
    assert (soft.youngs_modulus, stiff.youngs_modulus) == (5e6, 5e8)
    assert (mpos.cte, mneg.cte) == (0.01, -0.01)
    assert mpos.cte * scene.actuation.amplitude == pytest.approx(0.14)  # +-14 % size change
    assert all(m.density == 1e6 and m.poissons_ratio == 0.35 for m in scene.materials)


def test_task_fitness_measures():
    cfg = small_config(task={"sim_time": 1.0, "settle_time": 0.5, "direction_deg": 90.0})
    trace = FakeTrace([0.0, 0.5, 0.75, 1.0], [[5, 5, 0.0], [0.0, 0.0, 0.01], [0.0, 0.0, 0.05],
                                              [0.03, 0.04, 0.02]])
    assert locomotion_fitness(cfg, trace) == pytest.approx(5.0)  # settling motion is ignored
    assert jumping_fitness(cfg, trace) == pytest.approx(4.0)
    assert directed_fitness(cfg, trace) == pytest.approx(4.0)
    # the settle sample is interpolated when it falls between trace samples
    cfg2 = small_config(task={"sim_time": 1.0, "settle_time": 0.25})
    mid = FakeTrace([0.0, 0.5, 1.0], [[0, 0, 0], [0.02, 0, 0], [0.05, 0, 0]])
    assert locomotion_fitness(cfg2, mid) == pytest.approx(4.0)


def test_evaluate_batch_scores_valid_bodies_and_never_simulates_invalid_ones():
    cfg = small_config(task={"sim_time": 0.5, "settle_time": 0.1, "record_every": 0.05})
    genomes = [i.genome for i in initial_population(cfg)[:3]] + [base_genome(cfg).to_dict()]
    fake = FakeBatch()
    results = evaluate_batch(cfg, genomes, simulate_batch=fake)
    assert [r.status for r in results] == ["ok", "ok", "ok", "invalid"]
    assert len(fake.calls) == 1 and len(fake.calls[0]) == 3
    for g, r in zip(genomes[:3], results[:3], strict=True):
        n = decode(cfg, g).n_voxels
        assert r.fitness == pytest.approx(0.4 * 1e-3 * n * 0.9 / 0.01)
        assert r.objectives == {"fitness": r.fitness, "num_voxels": n, "energy": r.metrics["n_muscle"]}
        for key in ("fitness", "n_voxels", "n_muscle", "sim_time", "wall_s", "dt", "status"):
            assert key in r.metrics
    bad = results[3]
    assert bad.fitness is None and bad.reason == bad.metrics["reason"] and "empty" in bad.reason


def test_diverged_runs_have_no_fitness_and_a_reason():
    cfg = small_config()
    genomes = [i.genome for i in initial_population(cfg)[:2]]
    results = evaluate_batch(cfg, genomes, simulate_batch=FakeBatch(diverge_above=0))
    assert all(r.status == "diverged" and r.fitness is None and r.reason for r in results)


def test_dt_scale_halves_the_scene_time_step():
    cfg = small_config()
    fake = FakeBatch()
    evaluate_batch(cfg, [initial_population(cfg)[0].genome], dt_scale=0.5, simulate_batch=fake)
    assert fake.calls[0][0].dt_frac == pytest.approx(0.45)


def test_fragility_helpers():
    assert not is_fragile(10.0, 9.0) and is_fragile(92.0, 50.0)  # the quadruped of the issue
    assert is_fragile(1.0, None) and is_fragile(None, 1.0)
    assert relative_change(0.0, 0.0) == 0.0 and math.isinf(relative_change(0.0, 1.0))
    assert is_fragile(10.0, 11.5, threshold=0.1) and not is_fragile(10.0, 11.5, threshold=0.2)


def test_selecting_against_fragility_adds_an_objective_or_takes_the_minimum():
    cfg = small_config(fragility_selection="objective", objectives=["fitness", "age", "fragility"])
    genomes = [initial_population(cfg)[0].genome]
    fake = FakeBatch()
    (r,) = evaluate_batch(cfg, genomes, simulate_batch=fake)
    assert len(fake.calls) == 2  # full and half step
    assert r.objectives["fragility"] == pytest.approx(0.5)  # the fake moves half as far at half dt_frac
    assert r.metrics["fragile"] and r.metrics["fitness_half"] == pytest.approx(0.5 * r.fitness)
    cfg_min = small_config(fragility_selection="min_fitness")
    (m,) = evaluate_batch(cfg_min, genomes, simulate_batch=FakeBatch())
    assert m.fitness == pytest.approx(r.metrics["fitness_half"])


def test_a_malformed_genome_is_reported_not_raised():
    cfg = small_config()
    (r,) = evaluate_batch(cfg, [{"format": 99}], simulate_batch=FakeBatch())
    assert r.status == "invalid" and "malformed genome" in r.reason


def test_palette_materials_are_engine_materials_field_for_field():
    """MaterialConfig is a subset of engine.Material's fields (one mapping, name for name); its bounds lie
    inside the engine's MATERIAL_RANGES; its defaults are evosoro's, the engine's Voxelyze's."""
    import dataclasses

    from engine.materials import MATERIAL_RANGES, Material
    from evolution.config import MaterialConfig, load_run_config
    from evolution.tasks import palette_materials

    engine_fields = {f.name for f in dataclasses.fields(Material)}
    assert set(MaterialConfig.model_fields) <= engine_fields
    for name, (lo, hi, _unit) in MATERIAL_RANGES.items():
        metadata = MaterialConfig.model_fields[name].metadata
        bounds = {key: getattr(m, key) for m in metadata for key in ("ge", "le") if hasattr(m, key)}
        assert lo <= bounds["ge"] and bounds["le"] <= hi, name
    cfg = load_run_config({"palette": {"soft": {"name": "gel", "density": 1200.0, "mu_static": 0.2}}})
    soft = palette_materials(cfg)[0]
    assert (soft.name, soft.density, soft.mu_static, soft.youngs_modulus) == ("gel", 1200.0, 0.2, 5e6)
    assert soft.model == "linear" and soft.fail_stress is None  # fields the palette leaves at the engine's
    evosoro = MaterialConfig(name="m")
    assert (evosoro.density, evosoro.zeta_collision) == (1e6, 0.8) != (Material().density, Material().zeta_collision)
