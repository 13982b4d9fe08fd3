"""Measures the CUDA batch against the CPU batch on the standard evaluation: voxel-steps/s, evaluations/h.

    python -m voxevo.tools.bench_gpu [--out DIR] [--sizes 64,256,1024,4096,16384] [--steps 2000] ...

The standard evaluation is configs/evosoro_walker.yaml's task (evosoro's 6x6x6 bodies, 5 s with 1 s of
settling, floor, gravity, self-collision, four materials of which two actuated) on seeded smooth-noise
bodies of 100-216 voxels in the 6x6x6 box. A pool of --pool distinct robots is tiled to each batch size,
each robot's model built once (host preparation is measured on the pool, per robot). Each batch size
runs --steps steps on the GPU; the kernel rate (voxel-steps/s, launches and barriers included, compile
excluded: a warm-up batch compiles first) gives evaluations/h = rate / (voxels x steps of one 5 s
evaluation) x 3600, with and without the host's preparation. One batch (--full-size) runs the whole
5 s for a measured figure. The CPU batch (Numba threads, the default backend) runs --cpu-sizes at
--cpu-steps and twice that; the difference gives its stepping rate without fixed costs.
Figures go to stdout and DIR/gpu.json (DIR: --out, else $OUT, else the working directory).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "evosoro_walker.yaml"
FLOOR = 1e9  # voxel-steps/s the issue asks of an H100 for batches of several thousand robots


def _pool(n: int, box: int, seed: int):
    """n seeded standard-evaluation scenes and their models."""
    import numpy as np
    import yaml

    from engine.builder import build_model
    from evolution.config import load_run_config
    from evolution.tasks import build_scene
    from voxevo.tools.bench_common import blob_grid

    cfg = load_run_config(yaml.safe_load(CONFIG.read_text()))
    rng = np.random.default_rng(seed)
    lo = min(100, box**3 // 2)
    scenes = [build_scene(cfg, blob_grid(rng, box=box, voxels=(lo, box**3))) for _ in range(n)]
    models = {id(scenes[0]): build_model(scenes[0])}  # the first builds compile the builder's kernels
    t0 = time.perf_counter()
    models.update({id(s): build_model(s) for s in scenes[1:]})
    return scenes, models, (time.perf_counter() - t0) / max(n - 1, 1)


def _run(scenes, models, steps: int | None, backend: str, threads: int | None = None,
         sim_time: float | None = None) -> dict:
    """One batch of `scenes` (models reused): wall and kernel seconds, voxel-steps, statuses."""
    import engine.batch
    import engine.gpu.batch

    build = engine.batch.build_model
    engine.batch.build_model = lambda s, **kw: models[id(s)] if not kw else build(s, **kw)
    saved = engine.gpu.batch.MAX_THREADS
    if threads:
        engine.gpu.batch.MAX_THREADS = threads
    try:
        t0 = time.perf_counter()
        res = engine.batch.simulate_batch(scenes, time=sim_time, steps=steps, backend=backend)
        wall = time.perf_counter() - t0
    finally:
        engine.batch.build_model = build
        engine.gpu.batch.MAX_THREADS = saved
    voxel_steps = sum(r.final_positions.shape[0] * r.steps for r in res)
    ok = sum(r.status == "ok" for r in res)
    out = {"robots": len(scenes), "steps": steps, "time": sim_time, "wall_s": wall, "voxel_steps": voxel_steps,
           "ok": ok}
    if backend == "cuda":
        out.update(engine.gpu.batch.LAST_RUN)
    return out


def _eval_cost(scenes, models) -> tuple[float, float]:
    """Mean voxel-steps of one standard evaluation (its own 5 s at its own time step), and its
    simulated seconds."""
    from engine.simulation import scene_steps

    steps = [scene_steps(s, models[id(s)].dt) for s in scenes]
    voxel_steps = sum(models[id(s)].n_voxels * n for s, n in zip(scenes, steps, strict=True)) / len(scenes)
    return voxel_steps, sum(models[id(s)].dt * n for s, n in zip(scenes, steps, strict=True)) / len(scenes)


def _tile(scenes, n: int):
    return [scenes[i % len(scenes)] for i in range(n)]


def _gpu_name() -> str:
    from numba import cuda

    try:
        name = cuda.get_current_device().name
        return name.decode() if isinstance(name, bytes) else str(name)
    except Exception as exc:  # the simulator, or no device  # noqa: BLE001
        return f"unknown ({type(exc).__name__})"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m voxevo.tools.bench_gpu", description=__doc__.splitlines()[0])
    ints = lambda text: [int(x) for x in text.split(",") if x]  # noqa: E731
    ap.add_argument("--sizes", type=ints, default=[64, 256, 1024, 4096, 16384], help="GPU batch sizes")
    ap.add_argument("--steps", type=int, default=2000, help="steps per GPU measurement")
    ap.add_argument("--threads", type=ints, default=[64, 256],
                    help="threads per robot to compare with the default (128) at 4096 robots or the largest size")
    ap.add_argument("--full-size", type=int, default=1024, help="batch run for the whole 5 s (0: none)")
    ap.add_argument("--full-time", type=float, default=None, help="simulated s of that run (default: the task's)")
    ap.add_argument("--cpu-sizes", type=ints, default=[64, 256], help="CPU batch sizes")
    ap.add_argument("--cpu-steps", type=int, default=500, help="steps of the shorter CPU measurement")
    ap.add_argument("--budget-s", type=float, default=420.0,
                    help="skip a GPU measurement predicted to end past this many seconds from the start")
    ap.add_argument("--pool", type=int, default=256, help="distinct robots, tiled to each size")
    ap.add_argument("--box", type=int, default=6, help="body box edge, voxels (6: evosoro's)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="folder for gpu.json (default $OUT or .)")
    a = ap.parse_args(argv)

    from voxevo.tools.bench_common import machine_info

    report: dict = {"machine": machine_info(), "gpu": _gpu_name(), "simulator": os.environ.get(
        "NUMBA_ENABLE_CUDASIM", "") not in ("", "0"), "config": str(CONFIG.name), "args": {
        k: (str(v) if isinstance(v, Path) else v) for k, v in vars(a).items()}}
    say = lambda text: print(text, flush=True)  # noqa: E731, T201
    t0 = time.perf_counter()
    scenes, models, prep = _pool(a.pool, a.box, a.seed)
    cost, eval_s = _eval_cost(scenes, models)
    report.update(host_prep_s_per_robot=prep, eval_voxel_steps=cost,
                  mean_voxels=sum(m.n_voxels for m in models.values()) / len(models),
                  pool_voxels=[models[id(s)].n_voxels for s in scenes])
    say(f"pool: {a.pool} robots, {report['mean_voxels']:.0f} voxels on average, one evaluation "
        f"{cost:.3g} voxel-steps; host model build {prep * 1e3:.2f} ms/robot")
    t = time.perf_counter()
    _run(scenes[:2], models, 2, "cuda")
    report["gpu_compile_s"] = time.perf_counter() - t
    say(f"gpu ({report['gpu']}): compile + first launch {report['gpu_compile_s']:.1f} s")
    rows: list[dict] = []
    skipped: list[str] = []

    def affordable(label: str, voxel_steps: float) -> bool:
        """False (and noted) if the last measured rate says this run would end past the budget."""
        if not rows:
            return True
        rate = rows[-1]["voxel_steps_per_s"]
        if time.perf_counter() - t0 + voxel_steps / rate <= a.budget_s:
            return True
        skipped.append(label)
        say(f"skipped {label}: about {voxel_steps / rate:.0f} s at {rate:.3g} voxel-steps/s, past --budget-s")
        return False

    mean = report["mean_voxels"]
    for n in a.sizes:
        if not affordable(f"gpu {n} robots", n * mean * a.steps):
            continue
        r = _run(_tile(scenes, n), models, a.steps, "cuda")
        r["voxel_steps_per_s"] = r["voxel_steps"] / r["kernel_s"]
        r["evals_per_h"] = 3600 * r["voxel_steps_per_s"] / cost
        r["evals_per_h_with_host"] = 3600 * n / (n * prep + n * cost / r["voxel_steps_per_s"])
        rows.append(r)
        say(f"gpu {n:6d} robots x {a.steps} steps: kernel {r['kernel_s']:.3f} s, {r['voxel_steps_per_s']:.3g} "
            f"voxel-steps/s, {r['evals_per_h']:.3g} evaluations/h ({r['evals_per_h_with_host']:.3g} with host "
            f"preparation), threads/robot {r['threads']}")
    report["gpu_rows"] = rows
    if a.threads and a.sizes:
        n = 4096 if 4096 in a.sizes else max(a.sizes)
        report["gpu_threads"] = []
        for th in a.threads:
            if not affordable(f"gpu {n} robots at {th} threads/robot", n * mean * a.steps):
                continue
            r = _run(_tile(scenes, n), models, a.steps, "cuda", threads=th)
            r["voxel_steps_per_s"] = r["voxel_steps"] / r["kernel_s"]
            report["gpu_threads"].append(r)
            say(f"gpu {n} robots, {th} threads/robot: {r['voxel_steps_per_s']:.3g} voxel-steps/s")
    if a.full_size and affordable(f"gpu {a.full_size} robots, whole evaluation",
                                  a.full_size * cost * (a.full_time or eval_s) / eval_s):
        r = _run(_tile(scenes, a.full_size), models, None, "cuda", sim_time=a.full_time)
        r["evals_per_h_measured"] = 3600 * a.full_size / r["wall_s"]
        report["gpu_full"] = r
        say(f"gpu {a.full_size} robots, {a.full_time or 'whole'} s evaluation: {r['wall_s']:.1f} s wall "
            f"({r['kernel_s']:.1f} s kernel), {r['evals_per_h_measured']:.3g} evaluations/h measured, "
            f"{r['ok']} ok")
    t = time.perf_counter()
    _run(scenes[:2], models, 2, "cpu")
    report["cpu_compile_s"] = time.perf_counter() - t
    cpu_rows = []
    for n in a.cpu_sizes:
        short = _run(_tile(scenes, n), models, a.cpu_steps, "cpu")
        long = _run(_tile(scenes, n), models, 2 * a.cpu_steps, "cpu")
        rate = (long["voxel_steps"] - short["voxel_steps"]) / max(long["wall_s"] - short["wall_s"], 1e-9)
        row = {"robots": n, "short": short, "long": long, "voxel_steps_per_s": rate,
               "evals_per_h": 3600 * rate / cost}
        cpu_rows.append(row)
        say(f"cpu {n:6d} robots ({report['machine']['numba_threads']} threads): {rate:.3g} voxel-steps/s, "
            f"{row['evals_per_h']:.3g} evaluations/h")
    report["cpu_rows"] = cpu_rows
    big = [r for r in rows if r["robots"] >= 2048]
    report["floor_voxel_steps_per_s"] = FLOOR
    report["floor_met"] = bool(big) and all(r["voxel_steps_per_s"] >= FLOOR for r in big)
    best_cpu = max((r["voxel_steps_per_s"] for r in cpu_rows), default=None)
    if best_cpu and rows:
        report["speedup_best_gpu_over_best_cpu"] = max(r["voxel_steps_per_s"] for r in rows) / best_cpu
    report["skipped"] = skipped
    report["total_s"] = time.perf_counter() - t0
    folder = a.out or Path(os.environ.get("OUT", "."))
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "gpu.json").write_text(json.dumps(report, indent=1))
    say(f"floor {FLOOR:.0e} voxel-steps/s at >= 2048 robots: {'met' if report['floor_met'] else 'NOT met'}; "
        f"speedup over the CPU batch {report.get('speedup_best_gpu_over_best_cpu', float('nan')):.3g}x; "
        f"total {report['total_s']:.0f} s; wrote {folder / 'gpu.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
