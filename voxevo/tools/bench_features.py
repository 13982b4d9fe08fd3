"""Provides `voxevo bench --features`: what each engine feature costs, used and unused.

The engine compiles its step for the scene's feature bits (layout.F_*), so a feature a scene does not
use is not in its kernels. This benchmark shows what that buys, on one block:

- "bare": nothing but the lattice (one material, no gravity, floor, collisions, actuation, fixed
  voxels or loads);
- "<feature> unused": the bare scene, its kernels compiled with that feature's code in but the
  feature inert (zero gravity, a floor far below, zero amplitude, no fixed DOF, zero loads, one
  material): the cost a single kernel with run-time switches would make every scene pay;
- "<feature> used": the feature doing its work ("poisson": the volume effects of a material with nu = 0.35);
- "all unused": every feature compiled in, all inert (the one-kernel engine);
- "collisions, no pair in range": self-collision switched on for a lone block, whose surface voxels
  are all hop-excluded from each other: what the engine itself runs for such a scene.

Rows are timed in rounds (a new seeded order every round), each measurement next to one of "bare";
the cost is the median over rounds of bare's rate over the row's rate in the pair, minus one, so that
drift of the machine cancels. "bare, second copy" is the bare case again, built anew: its cost is the
noise of the measurement (where arrays land in memory moves a simulation's speed by a few %).
"""

from __future__ import annotations

import dataclasses
import statistics
import time

import numpy as np

from engine.layout import F_ALL, F_FLOOR, FEATURE_NAMES

FEATURES = ("gravity", "floor", "collisions", "actuation", "fixed", "loads", "materials", "poisson")
BIT = {name: bit for bit, name in FEATURE_NAMES.items()}


def _scene(shape, **kw):
    from engine.scene import Scene
    from voxevo.tools.bench_common import VOXEL_SIZE, block_material

    kw.setdefault("grid", np.ones(shape, np.int64))
    kw.setdefault("materials", [block_material()])
    return Scene(voxel_size=VOXEL_SIZE, name="features", **kw)


def _stirred(sim, seed: int = 0):
    """Gives the voxels a small seeded velocity field so that every link is strained."""
    rng = np.random.default_rng(seed)
    sim.set_motion(velocity=rng.normal(0.0, 0.01, (sim.model.n_voxels, 3)))
    return sim


def feature_cases(shape, features=FEATURES) -> list[tuple[str, object]]:
    """(row name, simulation factory) pairs: bare, then each feature unused and used, then all unused."""
    from engine.materials import Material
    from engine.scene import DOF_ALL, STANDARD_GRAVITY, Actuation, BoundaryCondition, Box
    from engine.simulation import Simulation
    from voxevo.tools.bench_common import block_material

    x, y, z = shape

    def make(extra_bits=0, lift=0.0, **kw):
        def build():
            sim = Simulation(_scene(shape, **kw), parallel=False)
            sim.features |= extra_bits
            sim.state.voxel_pos[:, 2] += lift
            return _stirred(sim)
        return build

    high = 100 * 0.01  # 100 voxels above the floor: never in contact
    two = np.ones(shape, np.int64)
    two[(np.indices(shape).sum(axis=0) % 2) == 1] = 2
    split = np.ones(shape, np.int64)
    split[:, :, z // 2] = 0  # two slabs one voxel apart: candidate pairs, no contact
    top = Box((0, 0, z - 1), (x, y, z))
    cases = [("bare", make()), ("bare, second copy", make())]  # the second shows the noise floor
    used = {
        "gravity": make(gravity=STANDARD_GRAVITY),
        "floor": make(gravity=STANDARD_GRAVITY, floor=True, lift=0.005),
        "collisions": make(grid=split, collisions=True),
        "actuation": make(materials=[Material(name="a", youngs_modulus=1e6, density=1e3, cte=0.01)],
                          actuation=Actuation(amplitude=10.0, period=0.05)),
        "fixed": make(boundary_conditions=[BoundaryCondition(where=Box((0, 0, 0), (1, y, z)), fixed=DOF_ALL)]),
        "loads": make(boundary_conditions=[BoundaryCondition(where=top, force=(0.0, 0.0, -0.01))]),
        "materials": make(grid=two, materials=[block_material(),
                                               Material(name="stiff", youngs_modulus=1e7, density=1e3)]),
        # volume effects: every link's stress and area from its voxels' transverse strains (physics.md 11.3)
        "poisson": make(materials=[dataclasses.replace(block_material(), poissons_ratio=0.35)], volume_effects=True),
    }
    for name in features:
        bit = BIT[name]
        cases.append((f"{name} unused", make(extra_bits=bit, lift=high if bit == F_FLOOR else 0.0)))
        cases.append((f"{name} used", used[name]))
    if tuple(features) == FEATURES:
        cases.append(("all unused", make(extra_bits=F_ALL, lift=high)))
        cases.append(("collisions, no pair in range", make(collisions=True)))
    return cases


def measure_features(shape=(10, 10, 10), threads: int = 1, steps: int | None = None, seconds: float = 0.5,
                     repeats: int = 5, features=FEATURES, log=None) -> list[dict]:
    """Times every case in turns; returns one row per case with its rate and cost against bare."""
    from voxevo.tools.bench_common import calibrate, set_threads

    set_threads(threads)
    sims = {}
    for name, build in feature_cases(shape, features):  # compile (or load) every variant, warm up
        if log:
            log(f"features: compiling / warming '{name}'")
        sims[name] = build()
        sims[name].step(2)
    bare = sims["bare"]

    def advance(k):
        before = bare.steps
        bare.step(k)
        return bare.steps - before

    n, _ = calibrate(advance, steps, seconds)

    def rate(sim):
        t0 = time.perf_counter()
        sim.step(n)
        return sim.model.n_voxels * n / (time.perf_counter() - t0)

    rates = {name: [] for name in sims}
    ratios = {name: [] for name in sims}
    rng = np.random.default_rng(0)
    for _ in range(repeats):
        for name in rng.permutation(list(sims)):  # a new seeded order each round
            # each case is timed next to a run of bare, in turn first or second: the pair's ratio
            # cancels the drift of the machine
            first = rng.integers(2) == 0
            a = rate(sims["bare"]) if first else None
            r = rate(sims[name])
            b = a if first else rate(sims["bare"])
            rates[name].append(r)
            ratios[name].append(b / r)
    rows = []
    for name, sim in sims.items():
        rows.append({
            "case": name, "voxels": sim.model.n_voxels, "links": sim.model.n_links, "threads": threads,
            "features": _names(sim.features), "steps": n, "repeats": repeats,
            "voxel_steps_per_s": statistics.median(rates[name]), "voxel_steps_per_s_min": min(rates[name]),
            "voxel_steps_per_s_max": max(rates[name]),
            "cost_vs_bare": 0.0 if name == "bare" else statistics.median(ratios[name]) - 1.0,
            "status": sim.status,
        })
    return rows


def _names(bits: int) -> str:
    return "+".join(FEATURE_NAMES[b] for b in sorted(FEATURE_NAMES) if bits & b) or "-"


def format_features(rows: list[dict]) -> str:
    """The feature rows as a fixed-width table."""
    head = (f"{'case':<30}{'compiled features':<58}{'voxel-steps/s median [min-max]':<32}"
            f"{'cost vs bare':>12}  status")
    lines = [head, "-" * len(head)]
    for r in rows:
        rate = (f"{r['voxel_steps_per_s'] / 1e6:.2f}M [{r['voxel_steps_per_s_min'] / 1e6:.2f}M-"
                f"{r['voxel_steps_per_s_max'] / 1e6:.2f}M]")
        lines.append(f"{r['case']:<30}{r['features']:<58}{rate:<32}{100 * r['cost_vs_bare']:>+11.1f}%"
                     f"  {r['status']}")
    return "\n".join(lines)


__all__ = ["FEATURES", "feature_cases", "format_features", "measure_features"]
