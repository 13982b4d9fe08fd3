"""Provides `voxevo bench evals`: evaluations per hour on the field's standard evaluation.

The standard evaluation is evosoro's examples/basic.py as configs/evosoro_walker.yaml describes it:
6x6x6 CPPN bodies through evosoro's material tree and validity rules, the four-material palette,
4 Hz actuation at amplitude 14, 5 s with 1 s of settling, DtFrac 0.9 on Voxelyze's step, floor and
self-collision. The set of bodies is seeded: a full cube first (every cell filled; soft, stiff and
both muscles), then random genomes drawn as a new population's are (evolution.operators.random_genome).
They run through the workers' batch path (worker.runner.run_batch with the physics evaluator: the
service's evaluation minus HTTP), after a compile-and-warm-up call that is not timed.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from voxevo.commands.common import CliError
from voxevo.tools.bench_common import set_threads

STANDARD_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "evosoro_walker.yaml"
DEFAULT_EVALS = 36  # the side-by-side measurement
SETTLE_SHARE = 0.2  # --sim-time keeps the standard's settling share (1 s of 5 s)
# Floating-point operations counted from the kernels (docs/performance.md, "Roofline"): a link in
# small- and in large-angle mode, a voxel's update (gather, floor contact at its share of the bottom
# layer, rotation), and per voxel the temperature update and the collision drift test. Divisions and
# square roots count one each; float32 roundings, negations, abs and comparisons none.
FLOPS_SMALL_LINK = 249
FLOPS_LARGE_LINK = 376
FLOPS_VOXEL = 199
LARGE_SHARE = 0.048  # of link-steps in the large-angle branch over the standard set (measured, docs)


def standard_config(path: Path = STANDARD_CONFIG, sim_time: float | None = None) -> dict[str, Any]:
    """The run config as a dict (what a worker receives); `sim_time` shortens the run, settling
    kept at the same share of it."""
    from evolution.yamlsafe import load_yaml_file

    data = load_yaml_file(path)
    if sim_time is not None:
        if not sim_time > 0:
            raise ValueError(f"sim time {sim_time} s: give a positive number of seconds")
        task = dict(data.get("task") or {})
        task["sim_time"] = float(sim_time)
        task["settle_time"] = SETTLE_SHARE * float(sim_time)
        task["record_every"] = min(float(task.get("record_every", 0.05)), task["settle_time"])
        data = {**data, "task": task}
    return data


def full_cube_genome(cfg):
    """A genome whose body fills every cell: shape from the bias input, muscle or tissue from x,
    muscle type from y, tissue type from z (so all four materials appear)."""
    from evolution.genome import CppnGenome, Edge
    from evolution.operators import base_genome

    g = base_genome(cfg)
    outs = {n.name: n.id for n in g.outputs}
    weights = {(4, outs["shape"]): 1.0, (0, outs["muscle_or_tissue"]): 1.0, (1, outs["muscle_type"]): 1.0,
               (2, outs["tissue_type"]): 1.0}  # input ids: x 0, y 1, z 2, d 3, b 4
    edges = [Edge(e.src, e.dst, weights.get((e.src, e.dst), e.weight)) for e in g.edges]
    return CppnGenome.make(g.nodes, edges, g.next_id)


def standard_genomes(cfg, n: int, seed: int) -> list[dict[str, Any]]:
    """n genome dicts: the full cube, then n - 1 valid random bodies from a generator seeded `seed`."""
    import numpy as np

    from evolution.operators import random_genome

    if n < 1:
        raise ValueError(f"{n} evaluations: give at least 1")
    rng = np.random.default_rng(seed)
    genomes = [full_cube_genome(cfg)]
    while len(genomes) < n:
        genomes.append(random_genome(cfg, rng)[0])
    return [g.to_dict() for g in genomes]


def evosoro_vxa(cfg, genome: dict[str, Any], fitness_file: str) -> str:
    """The genome's task scene as evosoro writes a VXA file for its voxelyzeMain: what `voxevo export`
    writes plus evosoro's `Simulator/GA` block, so that voxelyzeMain writes its result (FinalDist ...)
    to `fitness_file`. Both readers then run it as evosoro does, capped at nominal size (no
    `GrowthAmplitude`: evosoro's default 0, docs/vxa-dialects.md); the step is the same."""
    from voxevo.commands.replay import export_vxa

    text = export_vxa(cfg, {"id": 0, "genome": genome})
    ga = (f"    <GA>\n      <WriteFitnessFile>1</WriteFitnessFile>\n"
          f"      <FitnessFileName>{fitness_file}</FitnessFileName>\n    </GA>\n  </Simulator>")
    if text.count("  </Simulator>") != 1:
        raise ValueError("the exported VXA text has no single </Simulator> to add evosoro's GA block to")
    return text.replace("  </Simulator>", ga)


def export_standard_vxa(config: dict[str, Any], genomes: list[dict[str, Any]], directory: Path) -> list[dict]:
    """Writes the set as bench-00.vxa, bench-01.vxa ... (the bench's order) and manifest.json (per file:
    voxels, links, our time step and step count, for ordering and checking the C++ reference's runs)."""
    from engine.builder import build_model
    from engine.simulation import time_steps
    from evolution.config import load_run_config
    from worker.render import individual_scene

    cfg = load_run_config(config)
    directory.mkdir(parents=True, exist_ok=True)
    rows = []
    for k, g in enumerate(genomes):
        name = f"bench-{k:02d}"
        (directory / f"{name}.vxa").write_text(evosoro_vxa(cfg, g, f"{name}.xml"))
        model = build_model(individual_scene(cfg, g).validate())
        rows.append({"file": f"{name}.vxa", "voxels": model.n_voxels, "links": model.n_links, "dt": model.dt,
                     "steps": time_steps(cfg.task.sim_time, model.dt)})
    (directory / "manifest.json").write_text(json.dumps({"config": cfg.name, "sim_time": cfg.task.sim_time,
                                                         "robots": rows}, indent=1))
    return rows


def links_of(grid) -> int:
    """Face-adjacent pairs of filled cells: the body's links."""
    import numpy as np

    filled = np.asarray(grid) > 0
    return int(sum(np.count_nonzero(np.logical_and(np.take(filled, range(1, n), axis=a),
                                                   np.take(filled, range(n - 1), axis=a)))
                   for a, n in enumerate(filled.shape)))


def flops_per_voxel_step(links_per_voxel: float) -> float:
    """The counted floating-point operations of one voxel-step at this many links per voxel."""
    link = (1 - LARGE_SHARE) * FLOPS_SMALL_LINK + LARGE_SHARE * FLOPS_LARGE_LINK
    return links_per_voxel * link + FLOPS_VOXEL


def run_evals(config: dict[str, Any], genomes: list[dict[str, Any]], threads: int) -> dict[str, Any]:
    """Runs the genomes through the workers' batch path on `threads` Numba threads; returns the figures."""
    from evolution.config import load_run_config
    from evolution.decode import decode
    from worker.runner import Task, physics_evaluator, run_batch

    set_threads(threads)
    evaluator = physics_evaluator()
    tasks = [Task(k, f"bench-{k}", config, g) for k, g in enumerate(genomes)]
    t0 = time.perf_counter()
    warm = run_batch(tasks[:1], evaluator)[0].to_json()  # compiles (or loads) the kernels: not timed
    warm_s = time.perf_counter() - t0
    if warm["status"] == "failed":
        raise RuntimeError(f"the warm-up evaluation failed: {warm['reason']}")
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    reports = [r.to_json() for r in run_batch(tasks, evaluator)]  # what a worker would send
    wall = time.perf_counter() - t0
    cpu = time.process_time() - cpu0
    robots = []
    for r in reports:
        m = r["metrics"] or {}
        robots.append({"status": r["status"], "fitness": r["fitness"], "steps": int(m.get("steps", 0)),
                       "voxels": int(m.get("n_voxels", 0)), "dt": m.get("dt")})
    voxel_steps = sum(r["steps"] * r["voxels"] for r in robots)
    cfg = load_run_config(config)
    for r, g in zip(robots, genomes, strict=True):
        r["links"] = links_of(decode(cfg, g).grid)
    link_steps = sum(r["steps"] * r["links"] for r in robots)
    flops = flops_per_voxel_step(link_steps / max(voxel_steps, 1))
    return {
        "evaluations": len(reports), "threads": threads, "wall_s": wall, "cpu_s": cpu, "warmup_s": warm_s,
        "evaluations_per_hour": len(reports) / wall * 3600.0,
        "steps": sum(r["steps"] for r in robots), "voxel_steps": voxel_steps,
        "voxel_steps_per_s": voxel_steps / wall,
        "core_s_per_evaluation": wall * threads / len(reports),
        "links_per_voxel": link_steps / max(voxel_steps, 1), "flops_per_voxel_step": flops,
        "gflops_per_thread": flops * voxel_steps / wall / threads / 1e9,
        "statuses": {s: sum(r["status"] == s for r in robots) for s in sorted({r["status"] for r in robots})},
        "robots": robots,
    }


def format_evals(res: dict[str, Any], reference: float | None) -> str:
    """The figures as printed."""
    steps = sorted({r["steps"] for r in res["robots"]}, reverse=True)
    mix = ", ".join(f"{sum(r['steps'] == s for r in res['robots'])} x {s:,}" for s in steps)
    lines = [
        f"standard evaluation: {res['evaluations']} robots ({res['config_name']}, seed {res['seed']}, "
        f"full cube first), {res['sim_time']:g} s each, {res['threads']} thread(s)",
        f"wall {res['wall_s']:.2f} s (cpu {res['cpu_s']:.2f} s; warm-up {res['warmup_s']:.1f} s not counted)",
        f"evaluations/h: {res['evaluations_per_hour']:,.0f}",
        f"voxel-steps: {res['voxel_steps']:,} in {res['steps']:,} robot steps ({mix}) -> "
        f"{res['voxel_steps_per_s'] / 1e6:.2f} M voxel-steps/s "
        f"({res['voxel_steps_per_s'] / 1e6 / res['threads']:.2f} M per thread)",
        f"per robot: {res['core_s_per_evaluation']:.3f} core-s on average, "
        f"{res['voxel_steps'] / res['evaluations']:,.0f} voxel-steps",
        f"arithmetic: {res['flops_per_voxel_step']:.0f} flops per voxel-step (counted from the kernels, "
        f"{res['links_per_voxel']:.2f} links per voxel) -> {res['gflops_per_thread']:.2f} GFLOP/s per thread",
        "statuses: " + ", ".join(f"{k} {v}" for k, v in res["statuses"].items()),
    ]
    if reference:
        lines.append(f"against the reference's {reference:,.0f} evaluations/h: "
                     f"{res['evaluations_per_hour'] / reference:.3f}x")
    return "\n".join(lines)


def cmd_evals(args) -> int:
    """`voxevo bench evals`: generate the set, run it, print (and write) the figures."""
    from evolution.config import ConfigError, load_run_config

    try:
        config = standard_config(args.config, args.sim_time)
        cfg = load_run_config(config)
        genomes = standard_genomes(cfg, args.n, args.seed)
        if args.reference_rate is not None and not args.reference_rate > 0:
            raise ValueError(f"reference rate {args.reference_rate}: give evaluations per hour > 0")
        if args.export_vxa is not None:
            rows = export_standard_vxa(config, genomes, args.export_vxa)
            print(f"wrote {len(rows)} VXA files (evosoro's layout, seed {args.seed}, the bench's order) and "
                  f"manifest.json to {args.export_vxa}; nothing run")
            return 0
        res = run_evals(config, genomes, args.threads)
    except (ValueError, ConfigError, OSError) as exc:
        raise CliError(str(exc)) from None
    res.update(config_name=cfg.name, seed=args.seed, sim_time=cfg.task.sim_time, config=str(args.config),
               reference_rate=args.reference_rate, load_avg=list(os.getloadavg()))
    print(format_evals(res, args.reference_rate))
    if args.json:
        from voxevo.tools.bench_common import machine_info

        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"machine": machine_info(), "command": ["voxevo", *sys.argv[1:]],
                                         "evals": res}, indent=1))
    return 0


def add_bench_command(modes) -> None:
    """Registers `voxevo bench evals`."""
    q = modes.add_parser("evals", help="evaluations per hour on the standard evaluation (evosoro's basic.py)",
                         description="Runs N seeded evaluations of configs/evosoro_walker.yaml (a full cube "
                                     "first, then random CPPN bodies) through the workers' batch path and "
                                     "prints evaluations/h, voxel-steps/s and the cost per robot.")
    q.add_argument("-n", "--evaluations", dest="n", type=int, default=DEFAULT_EVALS,
                   help=f"evaluations (default {DEFAULT_EVALS})")
    q.add_argument("--threads", type=int, default=2, help="Numba threads (default 2)")
    q.add_argument("--seed", type=int, default=0, help="seed of the random bodies (default 0)")
    q.add_argument("--config", type=Path, default=STANDARD_CONFIG, help="run config (default the standard's)")
    q.add_argument("--sim-time", type=float, default=None, metavar="S",
                   help="simulated seconds per robot instead of the config's (settling at a fifth of it)")
    q.add_argument("--reference-rate", type=float, default=None, metavar="EVALS_PER_H",
                   help="print the ratio to this rate (e.g. the C++ reference's, docs/performance.md)")
    q.add_argument("--json", type=Path, default=None, help="write the figures here")
    q.add_argument("--export-vxa", type=Path, default=None, metavar="DIR",
                   help="write the set as VXA files for evosoro's voxelyzeMain (bench-NN.vxa, manifest.json) "
                        "and exit without running it")
    q.set_defaults(func=cmd_evals)
