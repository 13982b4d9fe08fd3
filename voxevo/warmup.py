"""Compiles (or loads from Numba's cache) the engine kernels a run will use, once, in one process.

`voxevo up` runs `warm_engine` in a child process before it starts its workers, so N workers do not
each compile the same kernels at the same time on a first run (a minute or more each). The kernels
are specialised on feature bits (engine/layout.py F_*): the batch path that evaluations use on the
union of a batch's robots' bits (always with F_MULTI), the lone `Simulation` that replays and videos
use on one scene's bits. Generation 0's bodies stand in for the run's: two steps of each distinct
feature set compile the same code a full evaluation runs.
"""

from __future__ import annotations

import signal
import time
import traceback
from typing import Any

# Lone-Simulation specialisations warmed: the commonest body's only. Each is a compile of its own (86 s
# measured alone on the 2 shared cores, load ~17; two took 330 s beside the workers); a champion with
# other feature bits is compiled by the worker that renders it.
MAX_LONE_VARIANTS = 1


def sample_scenes(config: dict[str, Any]) -> list[Any]:
    """The task scenes of generation 0's valid bodies (what the first evaluations simulate)."""
    from evolution.config import load_run_config
    from evolution.decode import decode
    from evolution.loop import initial_population
    from evolution.tasks import build_scene

    cfg = load_run_config(config)
    scenes = []
    for ind in initial_population(cfg):
        body = decode(cfg, ind.genome)
        if body.valid:
            scenes.append(build_scene(cfg, body.grid, body.phase))
    return scenes


def warm_engine(config: dict[str, Any], report: Any) -> None:
    """Child-process entry: compile the batch path, report, then the lone-Simulation path, report.

    Args:
        config: the run's effective config (JSON form).
        report: a queue that receives ("batch", (seconds, compiled)), then ("lone", (seconds, compiled)),
            or ("error", text); compiled: how many kernels that stage compiled (0: all came from the
            cache).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops this process; no traceback on Ctrl-C
    try:
        t0 = time.perf_counter()
        from engine.batch import simulate_batch
        from engine.builder import build_model
        from engine.layout import F_MULTI

        scenes = sample_scenes(config)
        if not scenes:
            report.put(("batch", (time.perf_counter() - t0, 0)))
            report.put(("lone", (0.0, 0)))
            return
        features = [build_model(s).features for s in scenes]
        first: dict[int, Any] = {}  # each distinct feature set, first body with it
        for bits, scene in zip(features, scenes, strict=True):
            first.setdefault(bits, scene)
        simulate_batch(scenes, steps=2)  # the union of every body's bits
        for scene in first.values():  # batches of one kind of body
            if build_model(scene).features | F_MULTI != _union(features) | F_MULTI:
                simulate_batch([scene], steps=2)
        compiled = cache_misses()
        report.put(("batch", (time.perf_counter() - t0, compiled)))
        t1 = time.perf_counter()
        from engine.simulation import Simulation

        common = sorted(first, key=lambda bits: -features.count(bits))[:MAX_LONE_VARIANTS]
        for bits in common:
            Simulation(first[bits]).run(steps=2)
        report.put(("lone", (time.perf_counter() - t1, cache_misses() - compiled)))
    except Exception:  # noqa: BLE001 - the workers then compile for themselves; say why
        report.put(("error", traceback.format_exc(limit=3)))


def cache_misses() -> int:
    """How many specialisations the engine's kernels compiled in this process (a kernel loaded from
    Numba's cache counts a hit, not a miss)."""
    import sys

    from numba.core.dispatcher import Dispatcher

    seen: set[int] = set()
    misses = 0
    for name, module in list(sys.modules.items()):
        if name != "engine" and not name.startswith("engine."):
            continue
        for obj in list(vars(module).values()):
            if isinstance(obj, Dispatcher) and id(obj) not in seen:
                seen.add(id(obj))
                misses += sum(obj.stats.cache_misses.values())
    return misses


def _union(bits: list[int]) -> int:
    out = 0
    for b in bits:
        out |= b
    return out
