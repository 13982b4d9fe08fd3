"""Provides `voxevo bench`: engine throughput, state memory, start-up time and a per-phase step profile."""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from voxevo.commands.common import CliError
from voxevo.tools import bench_evals, bench_search, bench_service
from voxevo.tools.bench_common import (
    VOXEL_SIZE,
    batch_scenes,
    block_scene,
    calibrate,
    machine_info,
    set_threads,
)

# Voxel counts of the reference table and their block shapes (X, Y, Z).
SIZES = {125: (5, 5, 5), 1000: (10, 10, 10), 4000: (20, 20, 10), 8000: (20, 20, 20), 27000: (30, 30, 30)}
QUICK_SIZES = "2x2x2,3x3x3"
SINGLE_SCENES = ("fixed", "floor", "collide")
BATCH_SCENES = ("batch", "batch-collide")
ALL_SCENES = SINGLE_SCENES + BATCH_SCENES
PRECISIONS = ("float64",)  # the engine keeps its state in float64 only
# Modes of `voxevo bench NAME ...`: modules with `add_bench_command(bench_subparsers)` (voxevo/tools/).
BENCH_MODULES: tuple = (bench_evals, bench_service, bench_search)


# --- measurement ---------------------------------------------------------------------------------
def parse_sizes(text: str) -> list[tuple[int, int, int]]:
    """'125,1000' or '6x6x6' -> block shapes."""
    shapes = []
    for item in filter(None, (s.strip() for s in text.split(","))):
        if "x" in item:
            shapes.append(tuple(int(v) for v in item.split("x")))
        elif int(item) in SIZES:
            shapes.append(SIZES[int(item)])
        else:
            raise ValueError(f"size {item}: give one of {sorted(SIZES)} or XxYxZ")
    return shapes


def state_bytes(model, state) -> int:
    """Bytes of every array of a Model and its State (links, contact lists and tables included)."""
    import numpy as np

    return sum(value.nbytes for obj in (model, state) for value in obj if isinstance(value, np.ndarray))


def peak_rss_mb() -> float:
    """The process's peak resident set so far, MiB (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _row(name, voxels, links, threads, driver, dt, dt_rule, steps, walls, cpus, done, nbytes, status) -> dict:
    """One result row; rates in voxel-steps per second from each repeat's wall (and process CPU) time."""
    rates = [voxels * d / w for d, w in zip(done, walls, strict=True) if w > 0]
    cpu_rates = [voxels * d / c for d, c in zip(done, cpus, strict=True) if c > 0]
    return {
        "scene": name, "voxels": int(voxels), "links": int(links), "threads": threads, "precision": "float64",
        "driver": driver, "dt": dt, "dt_rule": dt_rule, "steps": int(steps), "repeats": len(walls),
        "wall_s": statistics.median(walls), "voxel_steps_per_s": statistics.median(rates) if rates else 0.0,
        "voxel_steps_per_s_min": min(rates, default=0.0), "voxel_steps_per_s_max": max(rates, default=0.0),
        "cpu_s": statistics.median(cpus),
        "voxel_steps_per_cpu_s": statistics.median(cpu_rates) if cpu_rates else 0.0,
        "state_bytes": int(nbytes), "state_bytes_per_voxel": nbytes / voxels, "peak_rss_mb": peak_rss_mb(),
        "status": status,
    }


def measure_block(kind: str, shape, threads: int, steps: int | None, seconds: float, repeats: int,
                  dt_rule: str, driver: str = "auto") -> dict:
    """Times one block scene with the engine's choice of driver ('auto') or a forced one."""
    from engine.simulation import PARALLEL_MIN_VOXELS, Simulation

    set_threads(threads)
    parallel = {"auto": None, "serial": False, "parallel": True}[driver]
    sim = Simulation(block_scene(kind, shape, dt_rule), parallel=parallel)
    if kind != "fixed":
        sim.state.voxel_pos[:, 2] += 0.5 * VOXEL_SIZE  # dropped from half a voxel

    def run(n):
        before = sim.steps
        sim.step(n)
        return sim.steps - before

    n, _ = calibrate(run, steps, seconds)
    walls, cpus, done = [], [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        done.append(run(n))
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        if sim.status != "ok":
            break
    m = sim.model
    if parallel is None:
        parallel = m.n_voxels >= PARALLEL_MIN_VOXELS
    driver = "parallel" if parallel else "serial"
    return _row(kind, m.n_voxels, m.n_links, threads, driver, m.dt, dt_rule, n, walls, cpus, done,
                state_bytes(m, sim.state), sim.status)


def measure_batch(kind: str, robots: int, threads: int, steps: int | None, seconds: float, repeats: int,
                  dt_rule: str, seed: int = 0) -> dict:
    """Times whole simulate_batch calls (build, run, results: the workers' path) from rest; also
    reports the rate with the call's set-up (a 0-step call's time) taken out."""
    from engine.batch import simulate_batch
    from engine.builder import build_model, initial_state

    set_threads(threads)
    scenes = batch_scenes(robots, kind == "batch-collide", dt_rule, seed)
    sizes = [s.n_voxels for s in scenes]
    last: list = []

    def run(n):
        last[:] = simulate_batch(scenes, steps=n)
        return min(r.steps for r in last)

    run(1)
    setup = statistics.median(_batch_setup(scenes) for _ in range(3))
    n, _ = calibrate(run, steps, seconds, setup)
    walls, cpus, done = [], [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        run(n)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        done.append(sum(r.steps * v for r, v in zip(last, sizes, strict=True)) / sum(sizes))
    models = [build_model(s) for s in scenes]
    nbytes = sum(state_bytes(m, initial_state(m)) for m in models)
    diverged = sum(not r.ok for r in last)
    row = _row(kind, sum(sizes), sum(m.n_links for m in models), threads, "batch", models[0].dt, dt_rule, n,
               walls, cpus, done, nbytes, "ok" if not diverged else f"{diverged} diverged")
    stepping = [row["voxels"] * d / (w - setup) for d, w in zip(done, walls, strict=True) if w > setup]
    row.update(robots=robots, robot_voxels=[min(sizes), max(sizes)], setup_s=setup,
               voxel_steps_per_s_stepping=statistics.median(stepping) if stepping else None)
    return row


def _batch_setup(scenes) -> float:
    """Seconds simulate_batch spends outside the steps (models, tables, results): a 0-step call."""
    from engine.batch import simulate_batch

    t0 = time.perf_counter()
    simulate_batch(scenes, steps=0)
    return time.perf_counter() - t0


def add_scaling(rows: list[dict]) -> None:
    """Cost per voxel-step relative to the smallest size of the same scene and thread count."""
    for row in rows:
        peers = [r for r in rows if r["scene"] == row["scene"] and r["threads"] == row["threads"]
                 and r["voxel_steps_per_s"] > 0]
        if not peers or row["voxel_steps_per_s"] <= 0:
            row["cost_vs_smallest"] = None
            continue
        small = min(peers, key=lambda r: r["voxels"])
        row["cost_vs_smallest"] = small["voxel_steps_per_s"] / row["voxel_steps_per_s"]


def run_sweep(args, log) -> list[dict]:
    """Every (scene, size, thread count) of the arguments, in order."""
    rows = []
    for threads in args.threads:
        for kind in args.scenes:
            if kind in BATCH_SCENES:
                log(f"{kind}: {args.robots} robots, {threads} thread(s)")
                rows.append(measure_batch(kind, args.robots, threads, args.steps, args.seconds, args.repeats,
                                          args.dt_rule, args.seed))
                continue
            for shape in args.sizes:
                log(f"{kind}: {'x'.join(map(str, shape))}, {threads} thread(s)")
                rows.append(measure_block(kind, shape, threads, args.steps, args.seconds, args.repeats,
                                          args.dt_rule, args.driver))
    add_scaling(rows)
    return rows


# --- start-up ------------------------------------------------------------------------------------
def startup_child(what: str) -> dict:
    """In a fresh process: import, build and run the first step of a 1000-voxel floor scene or a batch."""
    t0 = time.perf_counter()
    from engine import Simulation, simulate_batch

    t_import = time.perf_counter() - t0
    if what == "batch":
        scenes = batch_scenes(4, False)
        t1 = time.perf_counter()
        simulate_batch(scenes, steps=1)
    else:
        sim = Simulation(block_scene("floor", SIZES[1000]))
        t1 = time.perf_counter()
        sim.step(1)
    t2 = time.perf_counter()
    return {"import_s": t_import, "first_step_s": t2 - t1, "in_process_s": t2 - t0}


def _spawn(what: str, env: dict) -> dict:
    """Runs startup_child in a new interpreter; adds the wall time from spawn to exit."""
    code = f"import json; from voxevo.tools.bench import startup_child; print(json.dumps(startup_child({what!r})))"
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    res["process_s"] = time.perf_counter() - t0
    return res


def measure_startup(repeats: int, cold: bool = True) -> dict:
    """Warm-cache start-up (median of repeats, after one priming run) and cold compile (fresh cache dir)."""
    root = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")])))
    out = {}
    for what in ("scene", "batch"):
        _spawn(what, env)
        warm = [_spawn(what, env) for _ in range(max(1, repeats))]
        out[f"{what}_warm"] = {k: statistics.median(w[k] for w in warm) for k in warm[0]}
        if cold:
            with tempfile.TemporaryDirectory(prefix="voxevo-numba-") as tmp:
                out[f"{what}_cold"] = _spawn(what, dict(env, NUMBA_CACHE_DIR=tmp))
    return out


# --- profile -------------------------------------------------------------------------------------
_PHASES: dict = {}


def phase_kernels() -> dict:
    """Repetition loops over the engine's own step passes (the drivers' parallel passes, compiled
    for the scene's feature bits), one per phase of a step; built on first use."""
    if not _PHASES:
        _PHASES.update(_compile_phases())
    return _PHASES


def _compile_phases() -> dict:
    """Builds the phase loops; each calls the driver pass it times."""
    from numba import literally, njit

    from engine.collision import _needs_rebuild, _rebuild_candidates
    from engine.drivers import _NJ, _contacts_pass, _links_pass, _voxels_pass
    from engine.kernels import _set_temperatures

    flags = dict(_NJ, cache=False)

    @njit(**flags)
    def links(features, reps, s, model, state):
        literally(features)
        for _ in range(reps):
            _links_pass(features, s, 0, model.link_ends.shape[0], model, state)

    @njit(**flags)
    def contacts(features, reps, s, model, state):
        literally(features)
        for _ in range(reps):
            _contacts_pass(features, s, 0, model.surf_ids.shape[0], model, state)

    @njit(**flags)
    def voxels(features, reps, model, state):
        literally(features)
        for _ in range(reps):
            _voxels_pass(features, model.robot_param[0], 0, model.voxel_mat.shape[0], model, state)

    @njit(**flags)
    def drift(reps, surf_ids, surf_watch, voxel_pos, limit):
        hits = 0
        for _ in range(reps):
            hits += _needs_rebuild(0, surf_ids.shape[0], surf_ids, surf_watch, voxel_pos, limit)
        return hits

    return {"links": links, "contacts": contacts, "voxels": voxels, "drift": drift,
            "temperatures": _set_temperatures, "rebuild": _rebuild_candidates}


def _snapshot(state) -> dict:
    """Copies of every State array."""
    return {name: getattr(state, name).copy() for name in state._fields}


def _restore(state, snap: dict) -> None:
    """Writes a snapshot back into the State's arrays."""
    for name, arr in snap.items():
        getattr(state, name)[...] = arr


def _time_phase(call, state, reps: int, chunk: int = 8) -> float:
    """Seconds per call of `call(k)` (k repetitions), state restored between chunks; compiled first."""
    snap = _snapshot(state)
    call(1)
    _restore(state, snap)
    total, left = 0.0, reps
    while left > 0:
        k = min(chunk, left)
        t0 = time.perf_counter()
        call(k)
        total += time.perf_counter() - t0
        _restore(state, snap)
        left -= k
    return total / reps


def _bound(loop, features: int, args: tuple):
    """loop(k, features, *args) as a callable of k, through its entry point for these features."""
    from engine.drivers import literal_entry

    entry = literal_entry(loop, (features, 1) + args, 1)
    return lambda k: entry(features, k, *args)


def _phase_calls(sim, kern: dict) -> dict:
    """Per-phase callables taking a repetition count, bound to the simulation's arrays."""
    from engine.layout import F_THERMAL

    m, st, sc = sim.model, sim.state, sim.scene
    s = float(sc.voxel_size)
    ns = m.surf_ids.shape[0]

    def temps(k):
        for _ in range(k):
            kern["temperatures"](0, sim.time, m, st)

    def rebuild(k):
        for _ in range(k):
            kern["rebuild"](0, ns, m.surf_ids, st.voxel_pos, m.excl_ptr, m.excl_ids, 2.5 * s, st.surf_watch,
                            st.col_nbr, st.col_count)

    f_links, f_contacts, f_voxels = sim.pass_features
    links = (s, m, st)
    voxels = (m, st)
    calls = {
        "link forces": _bound(kern["links"], f_links, links),
        "voxel update (incl. floor, friction)": _bound(kern["voxels"], f_voxels, voxels),
    }
    if sim.features & F_THERMAL:
        calls["temperatures"] = temps
    if ns:
        contacts = (s, m, st)
        calls["collision forces"] = _bound(kern["contacts"], f_contacts, contacts)
        calls["collision drift test"] = lambda k: kern["drift"](
            k, m.surf_ids, st.surf_watch, st.voxel_pos, 0.5 * s)
        calls["collision rebuild (per rebuild)"] = rebuild
    return calls


def _count_rebuilds(sim, steps: int) -> int:
    """Steps (of `steps`) after which a candidate rebuild had happened (surf_watch changed)."""
    import numpy as np

    count = 0
    for _ in range(steps):
        before = sim.state.surf_watch.copy()
        sim.step(1)
        count += not np.array_equal(before, sim.state.surf_watch)
    return count


def _profile_sim(sim, steps: int | None, seconds: float) -> dict:
    """Step time and per-phase seconds per step of one simulation, after a warm-up in motion."""
    def run(n):
        before = sim.steps
        sim.step(n)
        return sim.steps - before

    n, _ = calibrate(run, steps, seconds)
    walls = []
    for _ in range(3):
        t0 = time.perf_counter()
        done = run(n)
        walls.append((time.perf_counter() - t0) / max(done, 1))
    calls = _phase_calls(sim, phase_kernels())
    phases = {name: _time_phase(call, sim.state, n) for name, call in calls.items()}
    each = phases.pop("collision rebuild (per rebuild)", 0.0)
    watched = min(n, 1000)
    rate = _count_rebuilds(sim, watched) / watched if each else 0.0
    if sim.model.surf_ids.shape[0]:
        phases["collision rebuild (amortised)"] = each * rate
    m = sim.model
    return {"step_s": statistics.median(walls), "phase_s": phases, "rebuild_s_each": each,
            "rebuilds_per_step": rate, "voxels": m.n_voxels, "links": m.n_links,
            "surface_voxels": int(m.surf_ids.shape[0])}


def _sum_profiles(parts: list[dict]) -> dict:
    """Adds the profiles of several robots (a batch thread runs them one after another)."""
    out = {k: sum(p[k] for p in parts) for k in ("step_s", "voxels", "links", "surface_voxels")}
    out["phase_s"] = {k: sum(p["phase_s"][k] for p in parts) for k in parts[0]["phase_s"]}
    out["rebuilds_per_step"] = statistics.mean(p["rebuilds_per_step"] for p in parts)
    out["rebuild_s_each"] = statistics.mean(p["rebuild_s_each"] for p in parts)
    return out


def measure_profile(kind: str, shape, steps: int | None, seconds: float, dt_rule: str,
                    robots: int = 8, driver: str = "auto") -> dict:
    """Per-phase seconds of a step on one thread: a block, or `robots` batch robots in turn; the
    phases are the driver's own passes, compiled for the scene's features."""
    from engine.simulation import Simulation

    set_threads(1)
    parallel = driver != "serial"
    if kind in BATCH_SCENES:
        scenes = batch_scenes(robots, kind == "batch-collide", dt_rule)
        sims = [Simulation(s, parallel=parallel) for s in scenes]
    else:
        sims = [Simulation(block_scene(kind, shape, dt_rule), parallel=parallel)]
        if kind != "fixed":
            sims[0].state.voxel_pos[:, 2] += 0.5 * VOXEL_SIZE
    prof = _sum_profiles([_profile_sim(s, steps, seconds / len(sims)) for s in sims])
    prof.update(scene=kind, robots=len(sims), driver="parallel" if parallel else "serial",
                rate=prof["voxels"] / prof["step_s"])
    return prof


def fork_join_us(threads: list[int], reps: int = 200) -> dict:
    """Microseconds per empty parallel region (a step of the parallel driver has 3 or 4) per thread count."""
    import numpy as np
    from numba import njit, prange

    @njit(parallel=True)
    def regions(a, n):
        for _ in range(n):
            for i in prange(a.shape[0]):
                a[i] += 1.0

    a = np.zeros(64)
    regions(a, 1)
    out = {}
    for t in threads:
        set_threads(t)
        t0 = time.perf_counter()
        regions(a, reps)
        out[str(t)] = 1e6 * (time.perf_counter() - t0) / reps
    return out


# --- output --------------------------------------------------------------------------------------
def _mega(x: float) -> str:
    """A rate in millions."""
    return f"{x / 1e6:.2f}M"


def format_table(rows: list[dict]) -> str:
    """The sweep as a fixed-width table."""
    head = (f"{'scene':<14}{'voxels':>7}{'links':>7}{'thr':>4} {'driver':<9}{'precision':<8}{'steps':>8}"
            f"{'wall s':>9}  "
            f"{'voxel-steps/s median [min-max]':<30}{'/CPU-s':>7}{'cost x':>7}{'B/voxel':>8}{'peak MB':>9}"
            "  status")
    lines = [head, "-" * len(head)]
    for r in rows:
        lo, hi = _mega(r["voxel_steps_per_s_min"]), _mega(r["voxel_steps_per_s_max"])
        rate = f"{_mega(r['voxel_steps_per_s'])} [{lo}-{hi}]"
        cost = "" if r.get("cost_vs_smallest") is None else f"{r['cost_vs_smallest']:.2f}"
        lines.append(f"{r['scene']:<14}{r['voxels']:>7}{r['links']:>7}{r['threads']:>4} {r['driver']:<9}"
                     f"{r['precision']:<8}"
                     f"{r['steps']:>8}{r['wall_s']:>9.3g}  {rate:<30}"
                     f"{_mega(r['voxel_steps_per_cpu_s']):>7}{cost:>7}"
                     f"{r['state_bytes_per_voxel']:>8.0f}"
                     f"{r['peak_rss_mb']:>9.0f}  {r['status']}")
    return "\n".join(lines)


def format_startup(st: dict) -> str:
    """The start-up measurements as a table."""
    lines = ["start-up (fresh process; s)        process   import   first step"]
    for key, r in st.items():
        lines.append(f"  {key:<32}{r['process_s']:>8.2f}{r['import_s']:>9.2f}{r['first_step_s']:>13.2f}")
    return "\n".join(lines)


def format_profile(pr: dict) -> str:
    """The per-phase profile as a table: seconds per step and share of the serial step."""
    lines = [f"profile: {pr['scene']} ({pr['robots']} sim, {pr['driver']} driver), {pr['voxels']} voxels, "
             f"{pr['links']} links, "
             f"{pr['surface_voxels']} surface voxels, 1 thread; step {pr['step_s'] * 1e6:.1f} us "
             f"({_mega(pr['rate'])} voxel-steps/s)"]
    for name, sec in pr["phase_s"].items():
        lines.append(f"  {name:<38}{sec * 1e6:>10.1f} us  {100 * sec / pr['step_s']:>5.1f} %")
    rest = pr["step_s"] - sum(pr["phase_s"].values())
    lines.append(f"  {'rest (checks, loop, dispatch)':<38}{rest * 1e6:>10.1f} us  "
                 f"{100 * rest / pr['step_s']:>5.1f} %")
    if pr["rebuild_s_each"]:
        lines.append(f"  (a rebuild takes {pr['rebuild_s_each'] * 1e6:.1f} us; "
                     f"{pr['rebuilds_per_step']:.4f} per step)")
    return "\n".join(lines)


# --- command -------------------------------------------------------------------------------------
def add_commands(sub: argparse._SubParsersAction) -> None:
    """Registers `voxevo bench`."""
    p = sub.add_parser("bench", help="measure engine throughput, memory, start-up and a step profile",
                       description="Benchmark the engine on issue 3's reference scenes and the batch.")
    p.add_argument("--scenes", default=",".join(ALL_SCENES), help=f"comma list of {', '.join(ALL_SCENES)}")
    p.add_argument("--sizes", default=None,
                   help="block sizes: voxel counts or XxYxZ (default: the reference table's; 1000 with --features)")
    p.add_argument("--threads", default="1,2", help="comma list of Numba thread counts")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--steps", type=int, default=None, help="steps per measurement")
    g.add_argument("--seconds", type=float, default=1.0, help="target wall seconds per measurement")
    p.add_argument("--repeats", type=int, default=3, help="measurements per row (median, min, max)")
    p.add_argument("--precision", choices=PRECISIONS, default="float64", help="state precision")
    p.add_argument("--dt-rule", choices=("safe", "reference"), default="safe",
                   help="engine default, or Voxelyze's recommended step (the C++ figures' step)")
    p.add_argument("--driver", choices=("auto", "serial", "parallel"), default="auto",
                   help="single scenes: the engine's choice (parallel from 1000 voxels) or a forced driver")
    p.add_argument("--robots", type=int, default=64, help="robots in the batch scenes")
    p.add_argument("--seed", type=int, default=0, help="seed of the batch's bodies")
    p.add_argument("--json", type=Path, default=None, help="write the results here")
    p.add_argument("--quick", action="store_true", help="tiny sizes and steps (smoke test)")
    p.add_argument("--startup", action="store_true", help="measure start-up in fresh processes instead")
    p.add_argument("--no-cold", action="store_true", help="with --startup: skip the cold compile")
    p.add_argument("--profile", action="store_true", help="time each phase of a step (first scene and size)")
    p.add_argument("--features", nargs="?", const="all", default=None, metavar="LIST",
                   help="cost of each engine feature, used and unused, on one block (first size, first "
                        "thread count); LIST: comma list of gravity, floor, collisions, actuation, fixed, "
                        "loads, materials (default all)")
    p.add_argument("--against", type=Path, default=None, metavar="TREE",
                   help="this engine against another voxevo checkout's, side by side (one thread each on "
                        "its own core, cores swapped each round; first scene and size; --repeats rounds)")
    p.set_defaults(func=cmd_bench)
    if BENCH_MODULES:
        modes = p.add_subparsers(dest="bench_mode", metavar="MODE",
                                 help="a measurement of its own, with its own options (voxevo bench MODE -h)")
        for module in BENCH_MODULES:
            module.add_bench_command(modes)


def _resolve(args) -> None:
    if args.quick:
        args.sizes, args.steps, args.robots = QUICK_SIZES, args.steps or 8, 4
        args.repeats = min(args.repeats, 2)
    try:
        args.scenes = [s for s in args.scenes.split(",") if s]
        bad = [s for s in args.scenes if s not in ALL_SCENES]
        if bad:
            raise ValueError(f"unknown scene(s) {bad}; choose from {list(ALL_SCENES)}")
        if args.sizes is None:
            args.sizes = "1000" if args.features is not None else ",".join(map(str, SIZES))
        args.sizes = parse_sizes(args.sizes)
        args.threads = [int(t) for t in args.threads.split(",") if t]
        for t in args.threads:
            set_threads(t)
        if args.features is not None:
            from voxevo.tools.bench_features import FEATURES

            args.features = FEATURES if args.features == "all" else tuple(
                f for f in args.features.split(",") if f)
            bad = [f for f in args.features if f not in FEATURES]
            if bad or not args.features:
                raise ValueError(f"unknown feature(s) {bad}; choose from {list(FEATURES)}")
        if args.repeats < 1 or (args.steps is not None and args.steps < 1) or args.robots < 1:
            raise ValueError("repeats, steps and robots must be >= 1")
    except ValueError as exc:
        raise CliError(str(exc)) from None


def cmd_bench(args) -> int:
    """Runs the sweep, start-up or profile, prints it and writes the JSON."""
    def log(msg):
        print(f"voxevo bench: {msg}", file=sys.stderr, flush=True)

    _resolve(args)
    doc = {"machine": machine_info(), "command": ["voxevo", *sys.argv[1:]], "dt_rule": args.dt_rule}
    if args.startup:
        doc["startup"] = measure_startup(1 if args.quick else args.repeats, cold=not args.no_cold)
        print(format_startup(doc["startup"]))
    elif args.features is not None:
        from voxevo.tools.bench_features import format_features, measure_features

        doc["features"] = measure_features(args.sizes[0], args.threads[0], args.steps, args.seconds, args.repeats,
                                           args.features, log)
        print(format_features(doc["features"]))
    elif args.against is not None:
        from voxevo.tools.bench_ab import format_against, measure_against

        try:
            doc["against"] = measure_against(args.against, args.scenes[0], args.sizes[0], args.robots, args.seed,
                                             args.dt_rule, args.repeats, args.seconds, log)
        except ValueError as exc:
                    raise CliError(str(exc)) from None
        print(format_against(doc["against"]))
    elif args.profile:
        doc["profile"] = measure_profile(args.scenes[0], args.sizes[0], args.steps, args.seconds,
                                         args.dt_rule, min(args.robots, 8), args.driver)
        print(format_profile(doc["profile"]))
    else:
        doc["machine"]["fork_join_us"] = fork_join_us(args.threads)
        doc["rows"] = run_sweep(args, log)
        print(f"parallel region cost (us) by thread count: {doc['machine']['fork_join_us']}")
        print(format_table(doc["rows"]))
    doc["machine"]["load_avg_after"] = list(os.getloadavg())
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(doc, indent=1))
    return 0
