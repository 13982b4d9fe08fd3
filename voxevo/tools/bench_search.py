"""Provides `voxevo bench search`: search methods compared at an equal budget of fresh evaluations.

Each method is a run config: an algorithm or encoding applied to the base CONFIG (`afpo`, `nsga2`,
`mu_plus_lambda`, `random`, `map_elites`, `direct`), or a YAML file of its own that shares CONFIG's
lattice, palette and task (so every fitness measures the same thing). Each method runs once per seed
in this process tree (evolution.loop.run_local: the service's breeding, dedup and accounting), stopped
at `--evaluations` fresh evaluations (each distinct body simulated counts once; a copy of a body
already seen in the run counts nothing). A run's best is the best of its first N fresh evaluations in
id order, so a run that overshoots within its last generation gains nothing.

Printed per method: the best of each seed, mean, spread and range, the ratio of the means against the
baseline method, the seeds won against the baseline's run of the same seed, a one-sided Mann-Whitney
rank test, each run's champion re-simulated at half the time step (a champion that owes its fitness
to the step is fragile), and the champions' fill and materials. A PNG draws the best-so-far curves
over evaluations. Every run's record is kept in the output folder as JSON and reused when the same
command runs again (same config, seed and budget), so a long comparison can be stopped and resumed.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from voxevo.commands.common import CliError

# Methods that are changes to the base config.
ALGORITHMS = ("afpo", "nsga2", "mu_plus_lambda", "random", "map_elites")
ENCODINGS = ("direct",)
METHOD_NAMES = ALGORITHMS + ENCODINGS
SHARED_FIELDS = ("grid", "palette", "task")  # what every method must share with the base config
RECORD_FORMAT = 1
BODY_KEYS = ("n_voxels", "n_soft", "n_stiff", "n_muscle_pos", "n_muscle_neg")


@dataclass(frozen=True)
class Method:
    """One search method: its label, its config as written (the YAML's data with the method's
    change; what a run record's key is computed from, so a default added to RunConfig later keeps
    the records) and that config validated (JSON form), both before seed and budget."""

    label: str
    source: dict[str, Any]
    config: dict[str, Any]


def _load(path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """A config file's data as written and validated."""
    from evolution import yamlsafe
    from evolution.config import ConfigError, load_run_config

    try:
        raw = yamlsafe.load_yaml_file(path)
        return raw, load_run_config(raw if isinstance(raw, dict) else path).model_dump(mode="json")
    except (ConfigError, yamlsafe.YamlInputError) as exc:
        raise CliError(f"{path}: {exc}" if str(path) not in str(exc) else str(exc)) from None


def parse_methods(base_path: Path, specs: str) -> list[Method]:
    """The methods of a comma list: names applied to the base config, or YAML files.

    Raises:
        CliError: an unknown name, a file that does not load, a file whose lattice, palette or task
            differ from the base config's (naming the field), or a label given twice.
    """
    from evolution.config import ConfigError, load_run_config

    base_raw, base = _load(base_path)
    methods: list[Method] = []
    for spec in (s.strip() for s in specs.split(",")):
        if not spec:
            continue
        if spec in METHOD_NAMES:
            raw = copy.deepcopy(base_raw)
            raw["encoding" if spec in ENCODINGS else "algorithm"] = spec
            try:
                data = load_run_config(raw).model_dump(mode="json")
            except ConfigError as exc:
                raise CliError(f"--methods: {spec} on {base_path}: {exc}") from None
            methods.append(Method(spec, raw, data))
            continue
        path = Path(spec)
        if path.suffix not in (".yaml", ".yml") or not path.exists():
            raise CliError(f"--methods: {spec!r} is neither a method ({', '.join(METHOD_NAMES)}) "
                           "nor an existing .yaml config")
        raw, data = _load(path)
        for name in SHARED_FIELDS:
            if data[name] != base[name]:
                raise CliError(f"--methods: {spec}: its {name} differs from {base_path}'s; methods must "
                               "share the lattice, palette and task to be compared")
        methods.append(Method(path.stem, raw, data))
    if not methods:
        raise CliError("--methods: no method given")
    labels = [m.label for m in methods]
    if len(set(labels)) != len(labels):
        raise CliError(f"--methods: a label appears twice in {labels}")
    return methods


def run_config(method: Method, seed: int, budget: int) -> dict[str, Any]:
    """A method's config for one seed: stopped by the budget alone, no robustness re-evaluations
    during the run (each champion is re-simulated at half the step once, at the end)."""
    data = copy.deepcopy(method.source)
    data.update(seed=seed, max_evaluations=budget, generations=10_000_000, reevaluate_best=False)
    return data


def record_key(method: Method, seed: int) -> str:
    """What a stored run record was computed from: the method's config as written and the seed. The
    budget is not in it: the first N fresh evaluations of a run do not depend on when it stops, so a
    record of a larger budget serves a smaller one (truncated_record)."""
    text = json.dumps({"format": RECORD_FORMAT, "config": method.source, "seed": seed}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def fresh_evaluations(individuals: Sequence[Any]) -> list[Any]:
    """The run's fresh evaluations in id order: the first individual of each distinct body."""
    seen: set[str] = set()
    out = []
    for e in sorted(individuals, key=lambda e: e.id):
        key = e.individual.phenotype_key or e.metrics.get("phenotype")
        if key is None or key in seen:
            continue
        seen.add(key)
        out.append(e)
    return out


def best_so_far(fitnesses: Sequence[float | None]) -> list[float | None]:
    """The running maximum (None until the first fitness)."""
    out: list[float | None] = []
    best: float | None = None
    for f in fitnesses:
        if f is not None and (best is None or f > best):
            best = f
        out.append(best)
    return out


def body_counts(cfg: Any, genome: dict[str, Any]) -> dict[str, Any]:
    """A genome's body: its voxels in all and per material, and its fill of the lattice."""
    from evolution.decode import decode
    from evolution.descriptors import material_counts

    grid = decode(cfg, genome).grid
    counts = material_counts(grid)
    return {**counts, "fill": counts["n_voxels"] / grid.size}


def run_method(method: Method, seed: int, budget: int, evaluate: Callable[..., list[Any]] | None = None
               ) -> dict[str, Any]:
    """Runs one method for one seed and returns its record.

    Args:
        method: the method.
        seed: the run's seed.
        budget: fresh evaluations.
        evaluate: the evaluation function (default the engine's evaluate_batch); tests pass a fake.

    Returns:
        label, seed, budget, key, best (the best fitness of the first `budget` fresh evaluations),
        curve (best-so-far after each of them), champion (id, born, fitness, body counts, fill,
        fitness at half the time step, fragile, genome), generations, fresh and wall_s.
    """
    from evolution.config import load_run_config
    from evolution.evaluate import is_fragile
    from evolution.loop import run_local

    if evaluate is None:
        from evolution.evaluate import evaluate_batch as evaluate
    data = run_config(method, seed, budget)
    cfg = load_run_config(data)
    t0 = time.perf_counter()
    run = run_local(cfg, evaluate=evaluate)
    wall = time.perf_counter() - t0
    fresh = fresh_evaluations(list(run.individuals.values()))[:budget]
    fits = [None if e.is_worst else float(e.fitness) for e in fresh]
    curve = best_so_far(fits)
    improvements = []  # each new best: [evaluations so far, id, fitness, body counts]
    for k, (e, f) in enumerate(zip(fresh, fits, strict=True)):
        if f is not None and curve[k] == f and (k == 0 or curve[k - 1] != f):
            body = body_counts(cfg, e.individual.genome)
            improvements.append([k + 1, e.id, f, *(body[key] for key in BODY_KEYS)])
    scored = [e for e in fresh if not e.is_worst]
    champion = None
    if scored:
        best = max(scored, key=lambda e: (e.fitness, -e.id))
        half = evaluate(cfg, [best.individual.genome], dt_scale=0.5)[0]
        half_fitness = None if half.fitness is None or half.status != "ok" else float(half.fitness)
        champion = {"id": best.id, "born": best.individual.born, "fitness": float(best.fitness),
                    **body_counts(cfg, best.individual.genome),
                    "fitness_half": half_fitness,
                    "fragile": is_fragile(float(best.fitness), half_fitness, cfg.fragility_threshold),
                    "genome": best.individual.genome}
    return {"format": RECORD_FORMAT, "label": method.label, "seed": seed, "budget": budget,
            "archive": final_archive(cfg, run.population) if cfg.algorithm == "map_elites" else None,
            "key": record_key(method, seed), "best": curve[-1] if curve else None,
            "curve": [None if c is None else round(c, 6) for c in curve], "fresh": len(fresh),
            "generations": len(run.generations), "cells": cfg.n_cells, "champion": champion,
            "improvements": improvements,
            "wall_s": wall}


def final_archive(cfg: Any, population: Sequence[Any]) -> dict[str, Any]:
    """A MAP-Elites run's archive at its end (its last generation's elites, the budget's last
    generation included): coverage, QD score and each elite's fitness, descriptors and body."""
    from evolution.map_elites import build_archive

    archive = build_archive(cfg, population)
    names = archive.descriptors
    return {"descriptors": list(names), "bins": list(archive.bins), "coverage": archive.coverage,
            "qd_score": archive.qd_score,
            "elites": [{"cell": e.cell, "fitness": e.fitness, **{n: e.body.descriptors[n] for n in names},
                        "fill": e.body.descriptors["fill"], **e.body.counts} for e in archive.elites]}


def truncated_record(rec: dict[str, Any], budget: int) -> dict[str, Any]:
    """A run record cut to its first `budget` fresh evaluations: the curve, the best and the champion
    then (its half-step fitness is measured only for the record's own champion, else None)."""
    if budget >= rec["budget"]:
        return rec
    curve = rec["curve"][:budget]
    found = [imp for imp in rec.get("improvements") or [] if imp[0] <= budget]
    champion = None
    if found:
        _, ind_id, fitness, *body = found[-1]
        counts = dict(zip(BODY_KEYS, body, strict=True))
        champion = {"id": ind_id, "fitness": fitness, **counts, "fill": counts["n_voxels"] / rec["cells"],
                    "fitness_half": None, "fragile": None}
        if rec["champion"] is not None and rec["champion"]["id"] == ind_id:
            champion = rec["champion"]
    return {**rec, "budget": budget, "curve": curve, "best": found[-1][2] if found else None,
            "fresh": min(rec["fresh"], budget), "champion": champion, "archive": None,
            "improvements": found}


def _record_path(out: Path, label: str, seed: int) -> Path:
    return out / f"{label}-seed{seed}.json"


def stored_record(out: Path, method: Method, seed: int, budget: int) -> dict[str, Any] | None:
    """A record kept from an earlier run of the same method, seed and budget, else None."""
    path = _record_path(out, method.label, seed)
    try:
        rec = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    ok = (isinstance(rec, dict) and rec.get("key") == record_key(method, seed)
          and rec.get("budget", 0) >= budget)
    return truncated_record(rec, budget) if ok else None


def _worker(method: Method, seed: int, budget: int, threads: int) -> dict[str, Any]:
    """One run in a pool process, on `threads` Numba threads."""
    from voxevo.tools.bench_common import set_threads

    set_threads(threads)
    return run_method(method, seed, budget)


def run_all(methods: Sequence[Method], seeds: Sequence[int], budget: int, out: Path, jobs: int, threads: int,
            log: Callable[[str], None], run: bool = True) -> dict[str, dict[int, dict[str, Any]]]:
    """Runs every (method, seed) not already recorded in `out`, `jobs` at a time, seeds interleaved
    so that an interrupted comparison holds every method at its first seeds; returns the records.
    With `run` off, only the records already there (the report of a comparison still running)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    out.mkdir(parents=True, exist_ok=True)
    records: dict[str, dict[int, dict[str, Any]]] = {m.label: {} for m in methods}
    todo = []
    for seed in seeds:
        for m in methods:
            rec = stored_record(out, m, seed, budget)
            if rec is None:
                todo.append((m, seed))
            else:
                records[m.label][seed] = rec
    if todo and not run:
        log(f"{len(todo)} runs not yet recorded in {out}: "
            + ", ".join(f"{m.label} seed {seed}" for m, seed in todo))
        return records
    if todo:
        log(f"{len(todo)} runs to make ({sum(len(r) for r in records.values())} kept from {out}), "
            f"{jobs} at a time on {threads} thread(s) each")
    def keep(m: Method, seed: int, rec: dict[str, Any]) -> None:
        _record_path(out, m.label, seed).write_text(json.dumps(rec))
        records[m.label][seed] = rec
        log(f"{m.label} seed {seed}: best {_num(rec['best'])} in {rec['fresh']} fresh evaluations, "
            f"{rec['generations']} generations, {rec['wall_s']:.0f} s")

    if jobs == 1:  # in this process, one run after another
        for m, seed in todo:
            keep(m, seed, _worker(m, seed, budget, threads))
        return records
    with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(_worker, m, seed, budget, threads): (m, seed) for m, seed in todo}
        for future in as_completed(futures):
            m, seed = futures[future]
            keep(m, seed, future.result())
    return records


def _num(x: float | None, digits: int = 2) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def rank_test(a: Sequence[float], b: Sequence[float]) -> float | None:
    """One-sided Mann-Whitney U test that `a` tends to exceed `b` (exact where SciPy can): its p-value."""
    if len(a) < 2 or len(b) < 2:
        return None
    from scipy.stats import mannwhitneyu

    return float(mannwhitneyu(a, b, alternative="greater").pvalue)


def summarise(methods: Sequence[Method], records: dict[str, dict[int, dict[str, Any]]], seeds: Sequence[int],
              baseline: str) -> dict[str, Any]:
    """Per-method figures against the baseline method (see the module docstring)."""
    import numpy as np

    base = records.get(baseline, {})
    rows = []
    for m in methods:
        recs = [records[m.label][s] for s in seeds if s in records[m.label]]
        bests = [r["best"] for r in recs if r["best"] is not None]
        base_bests = [base[s]["best"] for s in seeds if s in base and base[s]["best"] is not None]
        wins = [int(r["best"] is not None and r["seed"] in base and base[r["seed"]]["best"] is not None
                    and r["best"] > base[r["seed"]]["best"]) for r in recs]
        champs = [r["champion"] for r in recs if r["champion"] is not None]
        mean = float(np.mean(bests)) if bests else None
        base_mean = float(np.mean(base_bests)) if base_bests else None
        rows.append({
            "label": m.label, "algorithm": m.config["algorithm"], "encoding": m.config.get("encoding", "cppn"),
            "seeds": [r["seed"] for r in recs], "bests": bests, "mean": mean,
            "sd": float(np.std(bests, ddof=1)) if len(bests) > 1 else None,
            "min": min(bests) if bests else None, "max": max(bests) if bests else None,
            "ratio": None if mean is None or not base_mean else mean / base_mean,
            "wins": None if m.label == baseline else sum(wins),
            "p_greater": None if m.label == baseline else rank_test(bests, base_bests),
            "champion_fill": [c["fill"] for c in champs],
            "champion_bodies": [{k: c[k] for k in BODY_KEYS} for c in champs],
            "full_lattice": sum(1 for c in champs if c["fill"] is not None and c["fill"] >= 1.0),
            "fragile": sum(1 for c in champs if c["fragile"]),
            "half_step": [c["fitness_half"] for c in champs],
            "wall_s": sum(r["wall_s"] for r in recs),
            "archives": [{"seed": r["seed"], **_archive_figures(r["archive"])} for r in recs if r.get("archive")],
        })
    return {"baseline": baseline, "methods": rows}


def _archive_figures(archive: dict[str, Any]) -> dict[str, Any]:
    """What a MAP-Elites archive holds along the fill axis."""
    fills = [e["fill"] for e in archive["elites"]]
    return {"coverage": archive["coverage"], "qd_score": archive["qd_score"], "elites": len(fills),
            "min_fill": min(fills, default=None), "max_fill": max(fills, default=None),
            "under_half": sum(f < 0.5 for f in fills), "full": sum(f >= 1.0 for f in fills),
            "best": max((e["fitness"] for e in archive["elites"]), default=None)}


def format_summary(summary: dict[str, Any], budget: int) -> str:
    """The comparison as a text table, then one line per method on its champions."""
    base = summary["baseline"]
    lines = [f"best fitness of each run's first {budget} fresh evaluations; baseline {base}",
             f"{'method':<16}{'runs':>5}{'mean':>8}{'sd':>7}{'min':>8}{'max':>8}{'x base':>8}{'wins':>6}"
             f"{'p (U)':>8}  per seed"]
    for r in summary["methods"]:
        wins = "-" if r["wins"] is None else f"{r['wins']}/{len(r['bests'])}"
        p = "-" if r["p_greater"] is None else f"{r['p_greater']:.3f}"
        ratio = "-" if r["ratio"] is None else f"{r['ratio']:.2f}"
        per_seed = " ".join(_num(b) for b in r["bests"])
        lines.append(f"{r['label']:<16}{len(r['bests']):>5}{_num(r['mean']):>8}{_num(r['sd']):>7}"
                     f"{_num(r['min']):>8}{_num(r['max']):>8}{ratio:>8}{wins:>6}{p:>8}  {per_seed}")
    lines.append("champions (fill of the lattice; soft/stiff/muscle+/muscle- voxels; fitness at half the step):")
    for r in summary["methods"]:
        shown = zip(r["champion_fill"], r["champion_bodies"], r["half_step"], strict=True)
        bodies = ", ".join(
            f"{_num(None if f is None else 100 * f, 0)}% "
            f"{b['n_soft']}/{b['n_stiff']}/{b['n_muscle_pos']}/{b['n_muscle_neg']} ({_num(h)})"
            for f, b, h in shown)
        lines.append(f"  {r['label']:<14} full lattice {r['full_lattice']}/{len(r['champion_fill'])}, "
                     f"fragile {r['fragile']} of {sum(h is not None for h in r['half_step'])} re-simulated, "
                     f"{r['wall_s'] / 60:.0f} min: {bodies}")
    for r in summary["methods"]:
        for a in r.get("archives") or []:
            lines.append(f"  {r['label']} archive of seed {a['seed']}: {a['elites']} elites "
                         f"({100 * a['coverage']:.0f} % of the cells), fill {_num(a['min_fill'])}-"
                         f"{_num(a['max_fill'])}, {a['under_half']} under half full, {a['full']} full, "
                         f"QD score {a['qd_score']:.1f}")
    return "\n".join(lines)


def plot_curves(records: dict[str, dict[int, dict[str, Any]]], budget: int, path: Path, title: str) -> None:
    """Best-so-far over fresh evaluations: each method's mean over seeds, its range shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=110)
    for label, by_seed in records.items():
        curves = [r["curve"] for r in by_seed.values() if r["curve"]]
        if not curves:
            continue
        n = min(len(c) for c in curves)
        arr = np.array([[np.nan if v is None else v for v in c[:n]] for c in curves], dtype=float)
        x = np.arange(1, n + 1)
        with np.errstate(all="ignore"):
            mean = np.nanmean(arr, axis=0)
        line, = ax.plot(x, mean, label=f"{label} ({len(curves)} seeds)")
        ax.fill_between(x, np.nanmin(arr, axis=0), np.nanmax(arr, axis=0), color=line.get_color(), alpha=0.15)
    ax.set_xlabel("fresh evaluations")
    ax.set_ylabel("best fitness so far [voxel lengths]")
    ax.set_xlim(1, budget)
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


def parse_seeds(text: str) -> list[int]:
    """--seeds: a count N (seeds 1..N) or a comma list of seeds and ranges ("1,3", "4-5").

    Raises:
        CliError: naming what is wrong.
    """
    try:
        if text.strip().isdigit():
            count = int(text)
            if count < 1:
                raise ValueError("at least 1")
            return list(range(1, count + 1))
        seeds: list[int] = []
        for part in (p.strip() for p in text.split(",") if p.strip()):
            low, _, high = part.partition("-")
            first, last = int(low), int(high or low)
            if first < 0 or last < first:
                raise ValueError(f"{part!r} is not a range of seeds")
            seeds.extend(s for s in range(first, last + 1) if s not in seeds)
        if not seeds:
            raise ValueError("no seed")
        return seeds
    except ValueError as exc:
        raise CliError(f"--seeds: {text!r}: {exc}") from None


def body_picture(cfg: Any, genome: dict[str, Any], size: int = 240) -> Any:
    """A decoded body at rest, drawn as the replay renderer draws it: (size, size, 3) uint8."""
    import numpy as np

    from engine.render import Camera, Renderer
    from evolution.decode import decode

    grid = decode(cfg, genome).grid
    cells = np.argwhere(grid > 0)
    h = cfg.task.voxel_size
    positions = (cells + 0.5) * h
    orientations = np.tile([1.0, 0.0, 0.0, 0.0], (len(cells), 1))
    colors = np.array([m.color for m in cfg.palette.materials()], dtype=float)[grid[tuple(cells.T)] - 1]
    renderer = Renderer(h, colors, cells, width=size, height=size, camera=Camera(follow=False))
    return renderer.render(positions, orientations, renderer.view_for(positions.mean(axis=0), positions))


def plot_champions(methods: Sequence[Method], records: dict[str, dict[int, dict[str, Any]]], path: Path) -> None:
    """Each run's champion at rest, a row per method, a column per seed, titled with its fitness and fill."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from evolution.config import load_run_config

    rows = [(m, [records[m.label][s] for s in sorted(records[m.label])]) for m in methods]
    rows = [(m, [r for r in recs if r.get("champion") and r["champion"].get("genome")]) for m, recs in rows]
    rows = [(m, recs) for m, recs in rows if recs]
    if not rows:
        return
    cols = max(len(recs) for _, recs in rows)
    fig, axes = plt.subplots(len(rows), cols, figsize=(1.9 * cols, 2.1 * len(rows)), dpi=100, squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for i, (m, recs) in enumerate(rows):
        cfg = load_run_config(m.config)
        for j, rec in enumerate(recs):
            champ = rec["champion"]
            axes[i][j].imshow(body_picture(cfg, champ["genome"]))
            axes[i][j].set_title(f"{m.label} s{rec['seed']}: {champ['fitness']:.1f}, "
                                 f"{100 * champ['fill']:.0f} % fill", fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def cmd_search(args) -> int:
    """Runs the comparison, prints it, writes summary.json, curves.png and champions.png into --out."""
    from voxevo.tools.bench_common import machine_info

    def log(msg: str) -> None:
        print(f"voxevo bench search: {msg}", file=sys.stderr, flush=True)

    seeds = parse_seeds(args.seeds)
    cores = os.cpu_count() or 1
    jobs = args.jobs or cores
    threads = args.threads or max(1, cores // jobs)
    if jobs < 1 or threads < 1:
        raise CliError("--jobs and --threads must be >= 1")
    methods = parse_methods(args.config, args.methods)
    for m in methods:
        if args.evaluations < m.config["population"]:
            raise CliError(f"--evaluations: {args.evaluations} is below one generation of {m.label} "
                           f"(population {m.config['population']})")
    labels = [m.label for m in methods]
    baseline = args.baseline or ("random" if "random" in labels else labels[0])
    if baseline not in labels:
        raise CliError(f"--baseline: {baseline!r} is not among the methods {labels}")
    out = args.out
    t0 = time.time()
    records = run_all(methods, seeds, args.evaluations, out, jobs, threads, log, run=not args.report_only)
    summary = summarise(methods, records, seeds, baseline)
    summary.update(command=["voxevo", *sys.argv[1:]], config=str(args.config), budget=args.evaluations,
                   seeds=seeds, machine=machine_info(), date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                   wall_s=time.time() - t0, jobs=jobs, threads=threads)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    title = f"{args.config.name}, {len(seeds)} seeds, {args.evaluations} fresh evaluations"
    plot_curves({m.label: records[m.label] for m in methods}, args.evaluations, out / "curves.png", title)
    plot_champions(methods, records, out / "champions.png")
    print(format_summary(summary, args.evaluations))
    print(f"records, summary.json, curves.png and champions.png in {out}")
    return 0


def prior_statistics(config: Path, draws: int, seed: int) -> dict[str, Any]:
    """What a config's random bodies look like (no simulation): `draws` random genomes drawn as its
    generation 0 and newcomers are (evolution.operators.random_genome), decoded and counted."""
    from collections import Counter

    import numpy as np

    from evolution.config import load_run_config
    from evolution.descriptors import material_counts
    from evolution.operators import random_genome

    cfg = load_run_config(config)
    rng = np.random.default_rng(seed)
    keys: Counter[str] = Counter()
    full = both = stiff = single = 0
    fills, muscle = [], []
    for _ in range(draws):
        _, body = random_genome(cfg, rng)
        keys[body.key()] += 1
        counts = material_counts(body.grid)
        full += body.n_voxels == body.grid.size
        both += bool(counts["n_muscle_pos"] and counts["n_muscle_neg"])
        stiff += bool(counts["n_stiff"])
        single += sum(bool(counts[k]) for k in BODY_KEYS[1:]) == 1
        fills.append(body.n_voxels / body.grid.size)
        muscle.append(body.n_muscle / body.n_voxels)
    return {"config": str(config), "draws": draws, "seed": seed, "distinct": len(keys),
            "commonest_two": sum(n for _, n in keys.most_common(2)) / draws, "full_lattice": full / draws,
            "both_muscles": both / draws, "one_material": single / draws, "any_stiff": stiff / draws,
            "mean_fill": float(np.mean(fills)), "mean_muscle_fraction": float(np.mean(muscle))}


def format_prior(st: dict[str, Any]) -> str:
    """The prior's statistics on one line each."""
    pct = lambda x: f"{100 * x:.0f} %"  # noqa: E731
    return "\n".join([
        f"{st['config']}: {st['draws']} random bodies (seed {st['seed']}), {st['distinct']} distinct; "
        f"the commonest two are {pct(st['commonest_two'])} of the draws",
        f"  fill the whole lattice {pct(st['full_lattice'])}, one material only {pct(st['one_material'])}, "
        f"both muscle types {pct(st['both_muscles'])}, any stiff voxel {pct(st['any_stiff'])}",
        f"  mean fill {pct(st['mean_fill'])}, mean muscle fraction {pct(st['mean_muscle_fraction'])}"])


def cmd_prior(args) -> int:
    """Prints the statistics of each config's random bodies."""
    if args.draws < 1:
        raise CliError(f"--draws: {args.draws}; at least 1")
    for config in args.configs:
        _load(config)  # a clear error for a bad file
        print(format_prior(prior_statistics(config, args.draws, args.seed)))
    return 0


def add_bench_command(modes) -> None:
    """Registers `voxevo bench search` and `voxevo bench prior`."""
    r = modes.add_parser(
        "prior", help="what a config's random bodies look like (no simulation)",
        description="Draws random genomes as a run's generation 0 does, decodes them and prints how many "
                    "are distinct, fill the lattice, hold one material, both muscles or stiff voxels.")
    r.add_argument("configs", type=Path, nargs="+", help="run configs")
    r.add_argument("--draws", type=int, default=400, help="random bodies per config (default 400)")
    r.add_argument("--seed", type=int, default=5, help="seed of the draws (default 5)")
    r.set_defaults(func=cmd_prior)
    q = modes.add_parser(
        "search", help="search methods at an equal budget of fresh evaluations, over seeds",
        description="Runs each method once per seed at the same number of fresh evaluations and compares "
                    "the best designs: mean, spread, wins per seed and a rank test against a baseline, "
                    "best-so-far curves (PNG) and the champions' bodies.")
    q.add_argument("config", type=Path, help="the base run config (lattice, palette, task)")
    q.add_argument("--methods", default="afpo,random,map_elites,direct",
                   help=f"comma list: {', '.join(METHOD_NAMES)} (applied to CONFIG) or YAML configs "
                        "(default afpo,random,map_elites,direct)")
    q.add_argument("--seeds", default="5",
                   help="runs per method: N for seeds 1..N, or a list of seeds and ranges, e.g. 4-5 or 1,3 "
                        "(default 5)")
    q.add_argument("--evaluations", type=int, default=1000, help="fresh evaluations per run (default 1000)")
    q.add_argument("--baseline", default=None, help="the method the others are compared with (default random)")
    q.add_argument("--jobs", type=int, default=None, help="runs at a time, one process each (default: cores)")
    q.add_argument("--threads", type=int, default=None, help="Numba threads per run (default cores / jobs)")
    q.add_argument("--out", type=Path, default=Path("runs/bench-search"),
                   help="folder of the run records (reused when the command runs again), summary.json and "
                        "curves.png (default runs/bench-search)")
    q.add_argument("--report-only", action="store_true",
                   help="run nothing: report the records already in --out (those missing are named)")
    q.set_defaults(func=cmd_search)
