"""Provides `voxevo bench --against TREE`: this checkout's engine against another's, side by side.

A shared VM's speed drifts by tens of percent over minutes, far more than most engine changes are
worth, so two sweeps taken minutes apart cannot tell a 5 % gain from the weather. Here both engines
run at the same time, one process each, one thread each, each pinned to its own core, and the
cores are swapped every round: whatever slows the machine slows both alike, and the ratio of the
two rates in a round is what is reported: this checkout's rate over the other's (median over rounds,
with min and max, and the median of the rounds on each core assignment).

TREE is another checkout of voxevo (e.g. `git worktree add /tmp/base HEAD~3`); its own engine,
with its own Numba cache, is imported in its process. The workload is built by the code of each
tree, with the same arguments: the batch of `--robots` seeded robots, or one block scene.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

WORKER = Path(__file__).resolve()


def _build(kind: str, size: tuple[int, int, int], robots: int, seed: int, dt_rule: str):
    """Returns run(n) -> voxel-steps done, for the batch or a block scene of the importing tree."""
    try:
        from voxevo.tools.bench_common import batch_scenes, block_scene
    except ImportError:  # a checkout from before the benchmarks left engine/
        from engine.bench import batch_scenes, block_scene

    if kind.startswith("batch"):
        from engine.batch import simulate_batch

        scenes = batch_scenes(robots, kind == "batch-collide", dt_rule, seed)
        voxels = sum(s.n_voxels for s in scenes)

        def run(n):
            simulate_batch(scenes, steps=n)  # the whole call, as the workers make it
            return voxels * n
    else:
        from engine import Simulation

        sim = Simulation(block_scene(kind, size, dt_rule))

        def run(n):
            sim.step(n)
            return sim.model.n_voxels * n
    return run


def worker(argv: list[str]) -> None:
    """Worker process: builds the workload, calibrates its steps to `seconds`, then answers each
    'go CPU' line on stdin with one measured rate (voxel-steps/s) on stdout."""
    kind, shape, robots, seed, dt_rule, seconds = argv
    import numba

    numba.set_num_threads(1)
    run = _build(kind, tuple(int(v) for v in shape.split("x")), int(robots), int(seed), dt_rule)
    n = 4
    run(n)  # compile or load the cache
    while True:
        t0 = time.perf_counter()
        run(n)
        wall = time.perf_counter() - t0
        if wall >= 0.5 * float(seconds) or n >= 1 << 20:  # a batch call's set-up is then a small share
            break
        n *= 4
    n = max(1, int(n * float(seconds) / max(wall, 1e-9)))
    print("ready", flush=True)
    for line in sys.stdin:
        parts = line.split()
        if len(parts) > 1 and hasattr(os, "sched_setaffinity"):
            os.sched_setaffinity(0, {int(parts[1])})
        t0 = time.perf_counter()
        done = run(n)
        print(done / (time.perf_counter() - t0), flush=True)


def _commit(tree: Path) -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=tree, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "?"


def measure_against(other: Path, kind: str, size: tuple[int, int, int], robots: int, seed: int, dt_rule: str,
                    rounds: int, seconds: float, log) -> dict:
    """Runs this tree (A) and `other` (B) side by side for `rounds` rounds; returns their rates and the
    ratios A / B (above 1: this checkout is faster)."""
    here = WORKER.parents[2]
    trees = {"A": here, "B": other.resolve()}
    for tree in trees.values():
        if not (tree / "engine" / "__init__.py").is_file():
            raise ValueError(f"{tree} is not a voxevo checkout (no engine/__init__.py)")
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else [0]
    together = len(cpus) >= 2
    shape = "x".join(map(str, size))
    procs = {}
    for name, tree in trees.items():
        env = dict(os.environ, PYTHONPATH=str(tree))
        procs[name] = subprocess.Popen(
            [sys.executable, "-P", str(WORKER), "worker", kind, shape, str(robots), str(seed), dt_rule, str(seconds)],
            cwd=tree, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    rates: dict[str, list[float]] = {"A": [], "B": []}
    try:
        for name, p in procs.items():
            log(f"{name}: {trees[name]} ({_commit(trees[name])}) compiling/warming up")
            if p.stdout.readline().strip() != "ready":
                raise RuntimeError(f"the worker of {trees[name]} failed (see its output above)")
        for r in range(rounds):
            order = ("A", "B") if r % 2 == 0 else ("B", "A")
            if together:  # both at once, on swapped cores
                for i, name in enumerate(order):
                    procs[name].stdin.write(f"go {cpus[i]}\n")
                    procs[name].stdin.flush()
                for name in order:
                    rates[name].append(float(procs[name].stdout.readline()))
            else:  # one core: alternate
                for name in order:
                    procs[name].stdin.write("go\n")
                    procs[name].stdin.flush()
                    rates[name].append(float(procs[name].stdout.readline()))
    finally:
        for p in procs.values():
            p.stdin.close()
            p.wait(timeout=60)
    ratio = [a / b for a, b in zip(rates["A"], rates["B"], strict=True)]
    return {
        "scene": kind, "voxels_shape": list(size), "robots": robots, "rounds": rounds, "together": together,
        "A": {"tree": str(trees["A"]), "commit": _commit(trees["A"]), "rates": rates["A"]},
        "B": {"tree": str(trees["B"]), "commit": _commit(trees["B"]), "rates": rates["B"]},
        "ratio_this_over_other": {"median": statistics.median(ratio), "min": min(ratio), "max": max(ratio),
                           "median_this_on_first_cpu": statistics.median(ratio[0::2]),
                           "median_this_on_second_cpu": statistics.median(ratio[1::2]) if rounds > 1 else None},
    }


def format_against(res: dict) -> str:
    lines = [f"{res['scene']}: {res['rounds']} rounds, one thread each, "
             + ("side by side on swapped cores" if res["together"] else "alternating on one core")]
    for name in ("A", "B"):
        r = res[name]["rates"]
        lines.append(f"  {name} {res[name]['commit']:>10}  median {statistics.median(r) / 1e6:6.2f}M "
                     f"[{min(r) / 1e6:.2f}M-{max(r) / 1e6:.2f}M] voxel-steps/s   {res[name]['tree']}")
    q = res["ratio_this_over_other"]
    split = "" if q["median_this_on_second_cpu"] is None else (
        f"  (by core assignment: {q['median_this_on_first_cpu']:.3f} / {q['median_this_on_second_cpu']:.3f})")
    lines.append(f"  A/B (this checkout over the other) median {q['median']:.3f} "
                 f"[{q['min']:.3f}-{q['max']:.3f}]{split}")
    return "\n".join(lines)


if __name__ == "__main__" and len(sys.argv) > 1 and sys.argv[1] == "worker":
    worker(sys.argv[2:])
