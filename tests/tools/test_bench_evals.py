"""`voxevo bench evals`: the standard set (seeded, a full cube first) and figures that follow from the
counted steps. Nothing here is timed; the run is 3 robots of 0.02 simulated seconds."""

import json

import numpy as np
import pytest

from voxevo.cli import main
from voxevo.tools.bench_evals import flops_per_voxel_step, standard_config, standard_genomes


def _cfg(sim_time=None):
    from evolution.config import load_run_config

    return load_run_config(standard_config(sim_time=sim_time))


def test_standard_set_is_seeded_and_starts_with_a_full_cube():
    from evolution.decode import decode

    cfg = _cfg()
    a = standard_genomes(cfg, 6, seed=3)
    assert a == standard_genomes(cfg, 6, seed=3)  # same seed, same bodies
    assert a[1:] != standard_genomes(cfg, 6, seed=4)[1:]
    phenos = [decode(cfg, g) for g in a]
    assert all(p.valid for p in phenos)
    cube = phenos[0].grid
    assert cube.shape == (6, 6, 6) and np.count_nonzero(cube) == 216
    assert set(np.unique(cube).tolist()) == {1, 2, 3, 4}  # soft, stiff, muscle+, muscle-
    assert not any(np.count_nonzero(p.grid) == 216 and np.array_equal(p.grid, cube) for p in phenos[1:])


def test_short_config_keeps_the_settling_share():
    cfg = _cfg(sim_time=0.5)
    assert cfg.task.sim_time == 0.5 and cfg.task.settle_time == pytest.approx(0.1)
    assert _cfg().task.sim_time == 5.0 and _cfg().task.settle_time == 1.0  # the standard: 5 s, 1 s settling


def test_bench_evals_figures_follow_the_counted_steps(tmp_path, capsys):
    from engine.builder import build_model
    from engine.simulation import time_steps
    from evolution.decode import decode
    from evolution.tasks import build_scene

    out = tmp_path / "evals.json"
    args = ["bench", "evals", "-n", "3", "--sim-time", "0.02", "--threads", "1", "--seed", "5",
            "--reference-rate", "1000", "--json", str(out)]
    assert main(args) == 0
    printed = capsys.readouterr().out
    res = json.loads(out.read_text())["evals"]
    cfg = _cfg(sim_time=0.02)
    expected = []
    for g in standard_genomes(cfg, 3, seed=5):
        p = decode(cfg, g)
        model = build_model(build_scene(cfg, p.grid).validate())
        expected.append((time_steps(0.02, model.dt), p.n_voxels, model.n_links))
    assert [(r["steps"], r["voxels"], r["links"]) for r in res["robots"]] == expected
    assert res["statuses"] == {"ok": 3}
    assert res["voxel_steps"] == sum(s * v for s, v, _ in expected)
    assert res["steps"] == sum(s for s, _, _ in expected)
    per_voxel = sum(s * n for s, _, n in expected) / res["voxel_steps"]
    assert res["flops_per_voxel_step"] == pytest.approx(flops_per_voxel_step(per_voxel), rel=1e-12)
    assert res["gflops_per_thread"] == pytest.approx(
        res["flops_per_voxel_step"] * res["voxel_steps_per_s"] / 1e9, rel=1e-12)
    assert res["evaluations_per_hour"] == pytest.approx(3 / res["wall_s"] * 3600, rel=1e-12)
    assert res["voxel_steps_per_s"] == pytest.approx(res["voxel_steps"] / res["wall_s"], rel=1e-12)
    assert res["core_s_per_evaluation"] == pytest.approx(res["wall_s"] / 3, rel=1e-12)
    assert f"evaluations/h: {res['evaluations_per_hour']:,.0f}" in printed
    assert f"{res['voxel_steps']:,}" in printed
    assert f"{res['evaluations_per_hour'] / 1000:.3f}x" in printed


@pytest.mark.parametrize("extra, message", [(["-n", "0"], "at least 1"), (["--sim-time", "-1"], "positive"),
                                            (["--reference-rate", "0"], "reference rate")])
def test_bench_evals_rejects_bad_input(extra, message, capsys):
    assert main(["bench", "evals", "--threads", "1", *extra]) == 2
    assert message in capsys.readouterr().err


def test_export_vxa_writes_the_set_for_evosoros_voxelyzemain(tmp_path, capsys):
    """`--export-vxa DIR`: the bench's bodies in its order, each a VXA file in evosoro's layout (its
    `Simulator/GA` block naming the result file) that engine.vxa reads back to the same body, materials,
    time step and step count as the bench's own model of it; nothing is run."""
    from engine.builder import build_model
    from engine.simulation import scene_steps, time_steps
    from engine.vxa import read_vxa
    from evolution.decode import decode
    from evolution.tasks import build_scene

    out = tmp_path / "vxa"
    assert main(["bench", "evals", "-n", "3", "--seed", "0", "--export-vxa", str(out)]) == 0
    assert "wrote 3 VXA files" in capsys.readouterr().out
    manifest = json.loads((out / "manifest.json").read_text())
    assert [r["file"] for r in manifest["robots"]] == ["bench-00.vxa", "bench-01.vxa", "bench-02.vxa"]
    cfg = _cfg()
    for k, (g, row) in enumerate(zip(standard_genomes(cfg, 3, seed=0), manifest["robots"], strict=True)):
        text = (out / row["file"]).read_text()
        assert f"<FitnessFileName>bench-{k:02d}.xml</FitnessFileName>" in text
        p = decode(cfg, g)
        ours = build_model(build_scene(cfg, p.grid).validate())  # what the bench runs
        scene = read_vxa(out / row["file"])
        assert np.array_equal(scene.grid, p.grid)
        assert [m.youngs_modulus for m in scene.materials] == [5e6, 5e8, 5e6, 5e6]
        assert [m.cte for m in scene.materials] == [0.0, 0.0, 0.01, -0.01]
        assert scene.stop_time == 5.0 and scene.actuation.start_time == 1.0 and scene.collisions
        assert scene.actuation.max_length_factor == 1.0  # evosoro's reading: no GrowthAmplitude, capped
        model = build_model(scene.validate())
        assert model.dt == ours.dt == row["dt"]
        assert scene_steps(scene, model.dt) == time_steps(5.0, ours.dt) == row["steps"]
        assert (model.n_voxels, model.n_links) == (ours.n_voxels, ours.n_links) == (row["voxels"], row["links"])
    # the cube holds the hard material; evosoro's voxelyzeMain runs these files for the same steps
    # (78,054 / 7,806 / 7,806 at dt 6.405864e-05 / 6.405863e-04 s; H7, 2026-12-21)
    assert [r["steps"] for r in manifest["robots"]] == [78054, 7806, 7806]
