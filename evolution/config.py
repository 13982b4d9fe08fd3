"""Provides RunConfig, the validated description of one evolution run, and its YAML loader."""

from __future__ import annotations

import json
import math
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    ValidationError,
    model_validator,
)

from evolution import yamlsafe

# Evosoro's hidden-node activation set (evolution-reference.md section 5.1) plus the two extras.
ActivationName = Literal[
    "sin", "abs", "neg_abs", "square", "neg_square", "sqrt_abs", "neg_sqrt_abs", "sigmoid", "gaussian"
]
EVOSORO_ACTIVATIONS: tuple[ActivationName, ...] = (
    "sin", "abs", "neg_abs", "square", "neg_square", "sqrt_abs", "neg_sqrt_abs")
# Objective names and whether each is maximised.
OBJECTIVE_MAXIMISE = {"fitness": True, "age": False, "num_voxels": False, "energy": False, "fragility": False}
ObjectiveName = Literal["fitness", "age", "num_voxels", "energy", "fragility"]
AlgorithmName = Literal["afpo", "nsga2", "mu_plus_lambda", "random", "map_elites"]
# Morphology descriptors a MAP-Elites archive can be laid over (evolution.descriptors defines each).
DescriptorName = Literal["fill", "muscle_fraction", "stiff_fraction", "elongation", "height"]
MAX_ARCHIVE_BINS = 100  # cells along one descriptor axis
MAX_ARCHIVE_CELLS = 10_000  # cells of a whole archive
FRAGILITY_THRESHOLD = 0.2  # relative fitness change at half the time step that flags a design as fragile
INT64_MAX = 2**63 - 1  # what SQLite (and the service) can store


class ConfigError(ValueError):
    """A run config that cannot be used; the message names the file (if any) and each field path."""

    def __init__(self, message: str, errors: list[str] | None = None, source: str | None = None):
        super().__init__(message)
        self.errors = errors or [message]
        self.source = source


class _Frozen(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)  # .inf / .nan refused


class GridConfig(_Frozen):
    """The design space: the bounding lattice the CPPN is evaluated on."""

    x: PositiveInt = Field(6, le=1024, description="cells of the design lattice along x [cells]")
    y: PositiveInt = Field(6, le=1024, description="cells of the design lattice along y [cells]")
    z: PositiveInt = Field(6, le=1024, description="cells of the design lattice along z (up) [cells]")

    @property
    def shape(self) -> tuple[int, int, int]:
        """(X, Y, Z) cells."""
        return (self.x, self.y, self.z)


class MaterialConfig(_Frozen):
    """One palette material, in SI units: a subset of engine.Material's fields, name for name.

    The defaults are evosoro's palette material (what every stored run was evaluated with), not
    engine.Material's, which are Voxelyze's CVX_Material::clear (what a VXA file without the tag
    means); each set is defined once, here and there. The bounds lie inside the engine's
    MATERIAL_RANGES (density is stricter: 1e9 kg/m^3, evosoro's scale). tests/evolution/
    test_evaluate_tasks.py checks both.
    """

    name: str = Field(max_length=200, description="the material's name (kept in exported VXA files)")
    # the engine's range (engine.materials.MATERIAL_RANGES)
    youngs_modulus: PositiveFloat = Field(5e6, ge=1e-2, le=1e13, description="Young's modulus [Pa]")
    poissons_ratio: float = Field(
        0.35, ge=0.0, lt=0.5,
        description="Poisson's ratio (exported; the engine does not model volume effects yet)")
    density: PositiveFloat = Field(
        1e6, ge=1e-3, le=1e9,
        description="density [kg/m^3]; the default, evosoro's, makes a 1 cm voxel weigh 1 kg")
    cte: float = Field(
        0.0, ge=-1.0, le=1.0,
        description="coefficient of thermal expansion, the relative size change per degree of actuation "
                    "[1/degC]; 0 for a passive material")
    temp_phase: float = Field(
        0.0, ge=-1e3, le=1e3,
        description="phase of this material's actuation [fraction of a period]")
    mu_static: float = Field(
        1.0, ge=0.0, le=100.0,
        description="static (stick) friction coefficient against the floor")
    mu_kinetic: float = Field(
        0.5, ge=0.0, le=100.0,
        description="kinetic (slip) friction coefficient against the floor")
    zeta_internal: float = Field(
        1.0, ge=0.0, le=100.0,
        description="damping ratio of the bonds between voxels (1: critically damped)")
    zeta_global: float = Field(
        0.01, ge=0.0, le=100.0,
        description="damping ratio of each voxel's motion relative to the world (drag)")
    zeta_collision: float = Field(
        0.8, ge=0.0, le=100.0,
        description="damping ratio of contacts with the floor and between voxels")
    color: tuple[float, float, float, float] = Field(
        (0.5, 0.5, 0.5, 1.0),
        description="red, green, blue and alpha, each from 0 to 1, for videos and exports")


def _material(name: str, e: float, cte: float, color: tuple[float, float, float, float]) -> MaterialConfig:
    return MaterialConfig(name=name, youngs_modulus=e, cte=cte, color=color)


class PaletteConfig(_Frozen):
    """The four materials of evosoro's palette; grid values 1..4 in this order."""

    soft: MaterialConfig = Field(
        _material("Passive_Soft", 5e6, 0.0, (0.0, 1.0, 1.0, 1.0)),
        description="grid value 1: the passive soft material")
    stiff: MaterialConfig = Field(
        _material("Passive_Hard", 5e8, 0.0, (0.0, 0.0, 1.0, 1.0)),
        description="grid value 2: the passive stiff material")
    muscle_pos: MaterialConfig = Field(
        _material("Active_+", 5e6, 0.01, (1.0, 0.0, 0.0, 1.0)),
        description="grid value 3: the muscle that expands while the temperature rises")
    muscle_neg: MaterialConfig = Field(
        _material("Active_-", 5e6, -0.01, (0.0, 1.0, 0.0, 1.0)),
        description="grid value 4: the counter-phase muscle (it contracts while the other expands)")

    def materials(self) -> list[MaterialConfig]:
        """Returns the materials in grid-index order (1 soft, 2 stiff, 3 muscle+, 4 muscle-)."""
        return [self.soft, self.stiff, self.muscle_pos, self.muscle_neg]


class CppnConfig(_Frozen):
    """CPPN activation functions."""

    hidden_activations: tuple[ActivationName, ...] = Field(
        EVOSORO_ACTIVATIONS, min_length=1, max_length=64,
        description="the functions a hidden CPPN node may compute (a mutation picks among them)")
    output_activation: ActivationName = Field("sigmoid", description="the function of every CPPN output node")


class DecoderConfig(_Frozen):
    """How CPPN outputs become a material grid, and which bodies are valid (of either encoding: a direct
    genome is the grid itself, then the same largest-component and validity rules)."""

    kind: Literal["evosoro", "argmax"] = Field(
        "evosoro",
        description="evosoro: a presence output, then a decision tree over material outputs; argmax: the "
                    "largest material output wins")
    phase_offset: bool = Field(
        False,
        description="one more CPPN output: a per-voxel actuation phase (fraction of a period); encoding: cppn "
                    "only")
    keep_largest_component: bool = Field(
        True,
        description="keep only the largest face-connected piece of the body")
    min_fill: float = Field(
        0.3, ge=0.0, le=1.0,
        description="a valid body fills at least this much of the design lattice [fraction of the cells]")
    min_muscle: float = Field(
        0.1, ge=0.0, le=1.0,
        description="a valid body has at least this much muscle [fraction of the cells]")


class MutationConfig(_Frozen):
    """Mutation operators (evolution-reference.md section 5.3) and the random initial genome."""

    max_attempts: PositiveInt = Field(
        1500, le=100_000,
        description="mutations tried per child until one changes the body and keeps it valid (then the "
                    "parent's copy is kept)")
    weight_sigma: PositiveFloat = Field(
        0.5, le=1e3,
        description="standard deviation of a weight mutation (weights stay between -1 and 1)")
    add_link_weight: PositiveFloat = Field(
        0.1, le=1e3,
        description="magnitude of a new link's weight (its sign is random)")
    init_add_node: NonNegativeInt = Field(
        5, le=10_000,
        description="add-node mutations applied to each random genome of generation 0")
    init_remove_node: NonNegativeInt = Field(
        0, le=10_000,
        description="remove-node mutations applied to each random genome of generation 0")
    init_add_link: NonNegativeInt = Field(
        10, le=10_000,
        description="add-link mutations applied to each random genome of generation 0")
    init_remove_link: NonNegativeInt = Field(
        5, le=10_000,
        description="remove-link mutations applied to each random genome of generation 0")
    init_mutate_function: NonNegativeInt = Field(
        100, le=10_000,
        description="activation-function mutations applied to each random genome of generation 0")
    init_mutate_weight: NonNegativeInt = Field(
        100, le=10_000,
        description="weight mutations applied to each random genome of generation 0")
    max_init_attempts: PositiveInt = Field(
        1000, le=10_000,
        description="redraws of a random genome of generation 0 until its body is valid")
    output_functions: bool = Field(
        True,
        description="whether activation-function mutations may change output nodes too (evosoro's rule); "
                    "false keeps every output's activation, so no output turns one-signed")

    @property
    def initial_mutations(self) -> int:
        """Mutations applied to each random genome of generation 0."""
        return (self.init_add_node + self.init_remove_node + self.init_add_link + self.init_remove_link
                + self.init_mutate_function + self.init_mutate_weight)


class DirectConfig(_Frozen):
    """The direct encoding (encoding: direct): one material per cell, mutated per cell."""

    mutation_rate: float | None = Field(
        None, gt=0.0, le=1.0,
        description="probability that a mutation redraws each cell's material; none: one over the number of "
                    "cells, so a child differs from its parent in about one cell [per cell]")
    empty_probability: float = Field(
        0.2, ge=0.0, lt=1.0,
        description="probability that a cell of a random genome (or a redrawn cell) is empty; the others "
                    "draw one of the four materials with equal chance")


class MapElitesConfig(_Frozen):
    """MAP-Elites (algorithm: map_elites): a grid archive over two morphology descriptors."""

    descriptors: tuple[DescriptorName, DescriptorName] = Field(
        ("fill", "muscle_fraction"),
        description="the two morphology descriptors the archive's axes measure: fill (filled fraction of "
                    "the lattice), muscle_fraction, stiff_fraction (of the body's voxels), elongation "
                    "(1 - shortest / longest extent), height (vertical extent over the lattice's)")
    bins: tuple[PositiveInt, PositiveInt] = Field(
        (10, 10),
        description=f"archive cells along each descriptor axis (at most {MAX_ARCHIVE_BINS} each, "
                    f"{MAX_ARCHIVE_CELLS} in all) [cells]")

    @model_validator(mode="after")
    def _check_shape(self) -> MapElitesConfig:
        if self.descriptors[0] == self.descriptors[1]:
            raise ValueError(f"descriptors: the two axes must differ, got {self.descriptors[0]!r} twice")
        for axis, n in enumerate(self.bins):
            if n > MAX_ARCHIVE_BINS:
                raise ValueError(f"bins.{axis}: {n} cells is over the limit {MAX_ARCHIVE_BINS}")
        if self.bins[0] * self.bins[1] > MAX_ARCHIVE_CELLS:
            raise ValueError(f"bins: {self.bins[0]} x {self.bins[1]} cells is over the limit {MAX_ARCHIVE_CELLS}")
        return self


class TaskConfig(_Frozen):
    """The task that scores a robot: its environment, timing, actuation and fitness."""

    kind: Literal["locomotion", "jumping", "directed"] = Field(
        "locomotion",
        description="what the fitness measures: locomotion, the horizontal distance travelled; jumping, the "
                    "peak height gained; directed, the distance along direction_deg (all in voxel lengths)")
    sim_time: PositiveFloat = Field(
        5.0, le=3600.0,
        description="simulated time of one evaluation, settling included [s]")
    settle_time: float = Field(
        1.0, ge=0.0,
        description="time at the start with the actuation off; the fitness counts from its end [s]")
    frequency: PositiveFloat = Field(
        4.0, le=1e4,
        description="frequency of the actuation's temperature sine [Hz]")
    amplitude: float = Field(
        14.0, ge=0.0, le=1e3,
        description="amplitude of the temperature sine [degC]; with CTE 0.01 that is a size change of +-14 %")
    voxel_size: PositiveFloat = Field(
        0.01, ge=1e-6, le=10.0,
        description="edge of a voxel, the lattice pitch [m]; fitness is counted in these lengths")
    gravity: float = Field(9.81, ge=0.0, le=1e3, description="gravitational acceleration along -z [m/s^2]")
    floor: bool = Field(True, description="a floor with friction at the bottom of the lattice")
    collisions: bool = Field(False, description="contacts between the robot's own surface voxels")
    direction_deg: float = Field(
        0.0, ge=-3600.0, le=3600.0,
        description="directed task: the heading, counter-clockwise from +x [degrees]")
    record_every: PositiveFloat = Field(
        0.02, ge=1e-6,
        description="simulated time between trace samples the fitness reads [s]")

    @model_validator(mode="after")
    def _settle_before_end(self) -> TaskConfig:
        if self.settle_time >= self.sim_time:
            raise ValueError(f"settle_time ({self.settle_time}) must be less than sim_time ({self.sim_time})")
        return self


class SimConfig(_Frozen):
    """Engine settings that every scene of the run gets."""

    dt_frac: PositiveFloat = Field(
        0.9, ge=1e-3, le=1.0,
        description="time step as a fraction of the dt_rule's step")
    dt_rule: Literal["safe", "reference"] = Field(
        "safe",
        description="safe: voxevo's stable step (damping and contact included); reference: Voxelyze's "
                    "recommended step")


class RunConfig(_Frozen):
    """Everything that defines an evolution run; with the seed, a run is reproducible."""

    name: str = Field("run", max_length=200, description="the run's name, shown in listings")
    seed: NonNegativeInt = Field(1, le=INT64_MAX, description="random seed: with it the run is reproducible")
    grid: GridConfig = Field(GridConfig(), description="the design lattice")
    palette: PaletteConfig = Field(PaletteConfig(), description="the four materials")
    cppn: CppnConfig = Field(CppnConfig(), description="CPPN activation functions")
    decoder: DecoderConfig = Field(DecoderConfig(), description="how CPPN outputs become a body")
    algorithm: AlgorithmName = Field(
        "afpo",
        description="the breeding scheme: age-fitness Pareto optimisation, NSGA-II, (mu + lambda), random "
                    "search (population new random bodies each generation) or MAP-Elites (map_elites)")
    encoding: Literal["cppn", "direct"] = Field(
        "cppn",
        description="the genome: a CPPN over the lattice, or direct (one material per cell, Cheney et al. "
                    "2013's baseline)")
    direct: DirectConfig = Field(DirectConfig(), description="the direct encoding's settings")
    map_elites: MapElitesConfig = Field(MapElitesConfig(), description="MAP-Elites' archive")
    population: PositiveInt = Field(
        15, le=1_000_000,
        description="individuals kept per generation [individuals]")
    newcomers: NonNegativeInt = Field(
        1, le=1_000_000,
        description="random individuals added per generation, AFPO and MAP-Elites only [individuals]")
    generations: NonNegativeInt = Field(
        1000, le=100_000_000,
        description="breeding steps after generation 0 [generations]")
    max_evaluations: PositiveInt | None = Field(
        None, le=INT64_MAX,
        description="stop breeding once this many fresh evaluations are spent: each distinct body "
                    "simulated counts once (an identical body reuses its result and counts nothing), so "
                    "methods compare at equal cost; none: no such limit [evaluations]")
    objectives: tuple[ObjectiveName, ...] = Field(
        ("fitness", "age"),
        description="what selection weighs; fitness first (AFPO needs age)")
    mutation: MutationConfig = Field(
        MutationConfig(),
        description="mutation operators and the random initial genomes")
    task: TaskConfig = Field(TaskConfig(), description="the task that scores a robot")
    sim: SimConfig = Field(SimConfig(), description="engine settings")
    fragility_threshold: PositiveFloat = Field(
        FRAGILITY_THRESHOLD, le=1e6,
        description="a re-evaluated design whose fitness changes by more than this at half the time step is "
                    "fragile [relative change]")
    reevaluate_best: bool = Field(True, description="re-evaluate each new best at half the time step")
    fragility_selection: Literal["none", "objective", "min_fitness"] = Field(
        "none",
        description="how fragility counts: not at all, as an objective, or by taking the lower of the two "
                    "fitnesses")
    workers: PositiveInt = Field(2, le=4096, description="a hint for local runs and voxevo up [processes]")

    @model_validator(mode="after")
    def _check_objectives(self) -> RunConfig:
        if not self.objectives or self.objectives[0] != "fitness":
            raise ValueError("objectives: the first objective must be 'fitness'")
        if len(set(self.objectives)) != len(self.objectives):
            raise ValueError("objectives: each objective may appear only once")
        if self.algorithm == "afpo" and "age" not in self.objectives:
            raise ValueError("objectives: AFPO needs 'age' among its objectives")
        if self.max_evaluations is not None and self.max_evaluations < self.population:
            raise ValueError(f"max_evaluations: {self.max_evaluations} is below one generation "
                             f"(population {self.population})")
        if "fragility" in self.objectives and self.fragility_selection != "objective":
            raise ValueError("objectives: 'fragility' needs fragility_selection: objective")
        if self.fragility_selection == "objective" and "fragility" not in self.objectives:
            raise ValueError("objectives: fragility_selection 'objective' needs 'fragility' in objectives")
        if self.encoding == "direct" and self.decoder.phase_offset:
            raise ValueError("decoder.phase_offset: a phase output needs encoding: cppn (a direct genome has "
                             "no phase per cell)")
        return self

    @property
    def objective_maximise(self) -> tuple[bool, ...]:
        """Whether each configured objective is maximised, in order."""
        return tuple(OBJECTIVE_MAXIMISE[name] for name in self.objectives)

    @property
    def sim_time(self) -> float:
        """Simulated seconds per evaluation (task.sim_time)."""
        return self.task.sim_time

    @property
    def n_cells(self) -> int:
        """Cells of the design lattice."""
        return self.grid.x * self.grid.y * self.grid.z


class RunLimits(_Frozen):
    """What one run may cost. The service applies these to every submitted config (its settings may
    lower or raise them) and `voxevo evolve` (in-process) applies them unless told `--no-limits`.

    Costs are counted in units that do not depend on the machine: a time step of one voxel
    (the engine does about 5 M voxel-steps/s per core, docs/performance.md), and a lattice cell decoded
    or a mutation applied by the breeder (about 35 us each in evolution.loop.initial_population).
    """

    population: PositiveInt = Field(10_000, description="most individuals per generation [individuals]")
    newcomers: NonNegativeInt = Field(
        10_000,
        description="most random newcomers per generation [individuals]")
    generations: NonNegativeInt = Field(100_000, description="most generations of a run [generations]")
    grid_axis: PositiveInt = Field(64, description="most lattice cells along any axis [cells]")
    grid_cells: PositiveInt = Field(
        32 * 32 * 32,
        description="most cells of the design lattice, the largest body [cells]")
    samples: PositiveInt = Field(
        100_000,
        description="most trace samples per evaluation, task.sim_time / task.record_every [samples]")
    # Breeder work per generation, in the request that creates the run or reports its last result:
    # (population + newcomers) x (grid cells + initial mutations per genome).
    breed_cost: PositiveInt = Field(
        500_000,
        description="most breeder work per generation, about 20 s of one core [cells and mutations]")
    # Simulation work of the whole run in voxel-steps: evaluations x grid cells x time steps per evaluation
    # (1e13 is about 23 core-days at 5 M voxel-steps/s).
    run_cost: PositiveFloat = Field(
        1e13,
        description="most simulation work of a run, about 23 core-days [voxel-steps]")


def estimated_steps(data: dict[str, Any]) -> int:
    """Time steps of one evaluation of a run config (its JSON form): task.sim_time over the time step.

    The step is sim.dt_frac times Voxelyze's reference step of the stiffest, lightest palette material,
    L sqrt(rho / E) / (2 pi) with L the voxel size; the engine's default (safe) rule is at most this
    (0.7-0.8 of it for evosoro's materials), so the estimate errs low by at most ~1.4x. A config without a
    task (a physics-free stand-in) counts one step.
    """
    task = data.get("task")
    if not isinstance(task, dict):
        return 1
    defaults = TaskConfig()
    sim_time = float(task.get("sim_time", defaults.sim_time))
    size = float(task.get("voxel_size", defaults.voxel_size))
    palette = data.get("palette")
    if not isinstance(palette, dict):
        palette = PaletteConfig().model_dump()
    mats = [m for m in palette.values() if isinstance(m, dict)] or [MaterialConfig(name="x").model_dump()]
    fields = MaterialConfig.model_fields  # a field left out has MaterialConfig's default
    e_max = max(float(m.get("youngs_modulus", fields["youngs_modulus"].default)) for m in mats)
    rho_min = min(float(m.get("density", fields["density"].default)) for m in mats)
    frac = float((data.get("sim") or {}).get("dt_frac", SimConfig().dt_frac))
    return reference_steps(sim_time, size, frac, e_max, rho_min)


def reference_steps(sim_time: float, voxel_size: float, dt_frac: float, e_max: float, rho_min: float) -> int:
    """Time steps of `sim_time` at dt_frac times Voxelyze's reference step of a material with
    Young's modulus e_max and density rho_min: voxel_size sqrt(rho_min / e_max) / (2 pi)."""
    dt = dt_frac * voxel_size * math.sqrt(rho_min / e_max) / (2.0 * math.pi)
    return max(1, math.ceil(sim_time / dt))


def _int(data: dict[str, Any], key: str, default: int) -> int:
    value = data.get(key, default)
    return value if isinstance(value, int) and not isinstance(value, bool) else default


def limit_errors(data: dict[str, Any], limits: RunLimits, prefix: str = "") -> list[str]:
    """The ways a run config (its JSON form, `model_dump(mode="json")`) is over the limits.

    Works on any config with the usual keys (population, newcomers, generations, grid, task, mutation),
    so the service can check a stand-in evolution's config too; absent keys count as their defaults.

    Returns:
        One line per limit broken, each naming the field, its value and the limit; empty when none.
    """
    out: list[str] = []
    population = _int(data, "population", 15)
    newcomers = _int(data, "newcomers", 0)
    generations = _int(data, "generations", 0)
    for key, value, limit in (("population", population, limits.population),
                              ("newcomers", newcomers, limits.newcomers),
                              ("generations", generations, limits.generations)):
        if value > limit:
            out.append(f"{prefix}{key}: {value} is over the limit {limit}")
    grid = data.get("grid")
    if not isinstance(grid, dict):
        grid = {}
    axes = [_int(grid, axis, 6) for axis in ("x", "y", "z")]
    for axis, n in zip("xyz", axes, strict=True):
        if n > limits.grid_axis:
            out.append(f"{prefix}grid.{axis}: {n} cells is over the limit {limits.grid_axis}")
    cells = math.prod(axes)
    if cells > limits.grid_cells:
        out.append(f"{prefix}grid: {cells} cells (body size) is over the limit {limits.grid_cells}")
    task = data.get("task") if isinstance(data.get("task"), dict) else None
    if task is not None:
        samples = math.ceil(float(task.get("sim_time", 5.0)) / float(task.get("record_every", 0.02)))
        if samples > limits.samples:
            out.append(f"{prefix}task.record_every: sim_time / record_every = {samples} trace samples is "
                       f"over the limit {limits.samples}")
    mutation = data.get("mutation") if isinstance(data.get("mutation"), dict) else None
    defaults = MutationConfig().model_dump()
    mutations = 0 if mutation is None else sum(
        _int(mutation, key, defaults[key]) for key in defaults if key.startswith("init_"))
    breed = (population + newcomers) * (cells + mutations)
    if breed > limits.breed_cost:
        out.append(f"{prefix}population: breeder cost per generation (population + newcomers) x "
                   f"(grid cells + initial mutations) = {population + newcomers} x {cells + mutations} = "
                   f"{breed:,} is over the limit {limits.breed_cost:,}")
    evaluations = population + generations * (population + newcomers)
    max_evaluations = data.get("max_evaluations")
    if isinstance(max_evaluations, int) and not isinstance(max_evaluations, bool):
        evaluations = min(evaluations, max_evaluations)
    steps = estimated_steps(data)
    cost = float(evaluations) * cells * steps
    if cost > limits.run_cost:
        out.append(f"{prefix}generations: run cost evaluations x grid cells x time steps = {evaluations:,} x "
                   f"{cells:,} x {steps:,} = {cost:.3g} voxel-steps is over the limit {limits.run_cost:.3g} "
                   f"(fewer generations, a smaller population or grid, or a shorter task.sim_time)")
    return out


def check_limits(cfg: RunConfig, limits: RunLimits | None = None) -> None:
    """Refuse a run config that is over the limits (the defaults when none are given).

    Raises:
        ConfigError: naming each field over its limit, e.g. "population: 20000 is over the limit 10000".
    """
    errors = limit_errors(cfg.model_dump(mode="json"), limits or RunLimits())
    if errors:
        raise ConfigError("; ".join(errors), errors=errors)


MAX_ERRORS = 10  # validation errors a ConfigError lists; the rest are counted


def _format_errors(exc: ValidationError) -> list[str]:
    """One line per validation error, the first MAX_ERRORS of them and a count of the rest (a list of
    60,000 bad values answered 60,000 lines, 5.4 MB)."""
    errors = exc.errors(include_url=False, include_context=False, include_input=False)
    lines = []
    for err in errors[:MAX_ERRORS]:
        loc = ".".join(str(part) for part in err["loc"])
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            msg = f"unknown field{_did_you_mean(err['loc'])}"
        lines.append(f"{loc}: {msg}" if loc else msg)
    if len(errors) > MAX_ERRORS:
        lines.append(f"and {len(errors) - MAX_ERRORS:,} more errors ({len(errors):,} in all)")
    return lines


def _size_error(data: Any) -> str | None:
    """Why a run config (a dict, as JSON or YAML gave it) is too large to validate: more than
    yamlsafe.MAX_NODES values, naming the collection where the count ran over; None when it is not."""
    limit = yamlsafe.MAX_NODES
    todo: list[tuple[str, Any]] = [("", data)]
    count = 1
    while todo:
        path, value = todo.pop()
        items = (list(value.items()) if isinstance(value, dict)
                 else list(enumerate(value)) if isinstance(value, list | tuple) else [])
        count += len(items)
        if count > limit:
            kind = "mapping" if isinstance(value, dict) else "list"
            return (f"{path or '(top level)'}: a {kind} of {len(items):,} values; a whole run config may "
                    f"hold {limit:,} (one holds a few hundred)")
        todo.extend((f"{path}.{k}" if path else str(k), v) for k, v in items)
    return None


def _did_you_mean(loc: tuple[Any, ...]) -> str:
    """', did you mean X?' for a misspelt field at `loc` (the closest field of the model it sits in),
    else ''."""
    import difflib
    import typing

    model: Any = RunConfig
    for part in loc[:-1]:
        field = model.model_fields.get(part) if isinstance(part, str) else None
        annotation = field.annotation if field is not None else None
        if not (isinstance(annotation, type) and issubclass(annotation, BaseModel)):
            annotation = next((a for a in typing.get_args(annotation)
                               if isinstance(a, type) and issubclass(a, BaseModel)), None)
        if annotation is None:
            return ""
        model = annotation
    close = difflib.get_close_matches(str(loc[-1]), list(model.model_fields), n=1, cutoff=0.6)
    return f", did you mean {close[0]!r}?" if close else f" (the fields here: {', '.join(model.model_fields)})"


def _read_source(source: Path | str | dict[str, Any]) -> tuple[Any, str | None]:
    """Returns (parsed data, file name or None) for a path, YAML text or dict (evolution.yamlsafe's bounds)."""
    if isinstance(source, dict):
        return source, None
    name = None
    try:
        if isinstance(source, Path) or ("\n" not in source and source.endswith((".yaml", ".yml"))):
            name = str(source)
            return yamlsafe.load_yaml_file(source), name
        return yamlsafe.parse_yaml(source), None
    except yamlsafe.YamlInputError as exc:
        raise ConfigError(str(exc), source=name) from None


def load_run_config(source: Path | str | dict[str, Any]) -> RunConfig:
    """Loads and validates a run config.

    Args:
        source: a path to a YAML file (a `Path`, or a string ending in .yaml/.yml), YAML text, or a dict.

    Returns:
        The frozen RunConfig.

    Raises:
        ConfigError: the file cannot be read or parsed, or a field is invalid; the message names the
            file and each bad field's dotted path, e.g. "task.sim_time: Input should be greater than 0".
    """
    if isinstance(source, RunConfig):
        return source
    data, name = _read_source(source)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        where = f"{name}: " if name else ""
        raise ConfigError(f"{where}a run config must be a mapping, got {type(data).__name__}", source=name)
    too_big = _size_error(data)
    if too_big is not None:  # before validation: its work and its errors grow with the values
        raise ConfigError((f"{name}: " if name else "") + too_big, source=name)
    try:
        return RunConfig.model_validate(data)
    except ValidationError as exc:
        errors = _format_errors(exc)
        where = f"{name}: " if name else ""
        raise ConfigError(where + "; ".join(errors), errors=errors, source=name) from None


def stored_run_config(config: dict[str, Any]) -> RunConfig:
    """The RunConfig of a run's stored (JSON) config, validated once per process for each distinct config.

    The service validates a config when the run is created and stores its JSON form; a worker gets that
    form with each job, and this keeps every job and render of the run from validating it again.

    Raises:
        ConfigError: the config does not validate.
    """
    return _stored_run_config(json.dumps(config, sort_keys=True))


@lru_cache(maxsize=64)
def _stored_run_config(key: str) -> RunConfig:
    return load_run_config(json.loads(key))
