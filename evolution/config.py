"""Provides RunConfig, the validated description of one evolution run, and its YAML loader."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, NonNegativeInt, PositiveFloat, PositiveInt, ValidationError
from pydantic import model_validator

# Evosoro's hidden-node activation set (evolution-reference.md section 5.1) plus the two extras.
EVOSORO_ACTIVATIONS = ("sin", "abs", "neg_abs", "square", "neg_square", "sqrt_abs", "neg_sqrt_abs")
ActivationName = Literal[
    "sin", "abs", "neg_abs", "square", "neg_square", "sqrt_abs", "neg_sqrt_abs", "sigmoid", "gaussian"
]
# Objective names and whether each is maximised.
OBJECTIVE_MAXIMISE = {"fitness": True, "age": False, "num_voxels": False, "energy": False, "fragility": False}
ObjectiveName = Literal["fitness", "age", "num_voxels", "energy", "fragility"]


class ConfigError(ValueError):
    """A run config that cannot be used; the message names the file (if any) and each field path."""

    def __init__(self, message: str, errors: list[str] | None = None, source: str | None = None):
        super().__init__(message)
        self.errors = errors or [message]
        self.source = source


class _Frozen(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class GridConfig(_Frozen):
    """The design space: the bounding lattice the CPPN is evaluated on."""

    x: PositiveInt = 6
    y: PositiveInt = 6
    z: PositiveInt = 6

    @property
    def shape(self) -> tuple[int, int, int]:
        """(X, Y, Z) cells."""
        return (self.x, self.y, self.z)


class MaterialConfig(_Frozen):
    """One palette material, in SI units (fields as engine.Material)."""

    name: str
    youngs_modulus: PositiveFloat = 5e6  # Pa
    poissons_ratio: float = Field(0.35, ge=0.0, lt=0.5)
    density: PositiveFloat = 1e6  # kg/m^3, evosoro's value (1 kg per 1 cm voxel)
    cte: float = 0.0  # 1/degC
    temp_phase: float = 0.0  # fraction of a period
    mu_static: float = Field(1.0, ge=0.0)
    mu_kinetic: float = Field(0.5, ge=0.0)
    zeta_internal: float = Field(1.0, ge=0.0)
    zeta_global: float = Field(0.01, ge=0.0)
    zeta_collision: float = Field(0.8, ge=0.0)
    color: tuple[float, float, float, float] = (0.5, 0.5, 0.5, 1.0)


def _material(name: str, e: float, cte: float, color: tuple[float, float, float, float]) -> MaterialConfig:
    return MaterialConfig(name=name, youngs_modulus=e, cte=cte, color=color)


class PaletteConfig(_Frozen):
    """The four materials of evosoro's palette; grid values 1..4 in this order."""

    soft: MaterialConfig = _material("Passive_Soft", 5e6, 0.0, (0.0, 1.0, 1.0, 1.0))
    stiff: MaterialConfig = _material("Passive_Hard", 5e8, 0.0, (0.0, 0.0, 1.0, 1.0))
    muscle_pos: MaterialConfig = _material("Active_+", 5e6, 0.01, (1.0, 0.0, 0.0, 1.0))
    muscle_neg: MaterialConfig = _material("Active_-", 5e6, -0.01, (0.0, 1.0, 0.0, 1.0))

    def materials(self) -> list[MaterialConfig]:
        """Returns the materials in grid-index order (1 soft, 2 stiff, 3 muscle+, 4 muscle-)."""
        return [self.soft, self.stiff, self.muscle_pos, self.muscle_neg]


class CppnConfig(_Frozen):
    """CPPN activation functions."""

    hidden_activations: tuple[ActivationName, ...] = Field(EVOSORO_ACTIVATIONS, min_length=1)
    output_activation: ActivationName = "sigmoid"


class DecoderConfig(_Frozen):
    """How CPPN outputs become a material grid, and which bodies are valid."""

    kind: Literal["evosoro", "argmax"] = "evosoro"
    phase_offset: bool = False  # one more output: per-voxel actuation phase (fraction of a period)
    keep_largest_component: bool = True
    min_fill: float = Field(0.3, ge=0.0, le=1.0)  # fraction of the bounding grid that must be filled
    min_muscle: float = Field(0.1, ge=0.0, le=1.0)  # fraction of the bounding grid that must be muscle


class MutationConfig(_Frozen):
    """Mutation operators (evolution-reference.md section 5.3) and the random initial genome."""

    max_attempts: PositiveInt = 1500  # neutral-mutation rejection bound
    weight_sigma: PositiveFloat = 0.5
    add_link_weight: PositiveFloat = 0.1
    init_add_node: NonNegativeInt = 5
    init_remove_node: NonNegativeInt = 0
    init_add_link: NonNegativeInt = 10
    init_remove_link: NonNegativeInt = 5
    init_mutate_function: NonNegativeInt = 100
    init_mutate_weight: NonNegativeInt = 100
    max_init_attempts: PositiveInt = 1000  # redraws of a random genome until its body is valid


class TaskConfig(_Frozen):
    """The task that scores a robot: its environment, timing, actuation and fitness."""

    kind: Literal["locomotion", "jumping", "directed"] = "locomotion"
    sim_time: PositiveFloat = 5.0  # s, including settling
    settle_time: float = Field(1.0, ge=0.0)  # s, actuation off and COM reference not yet taken
    frequency: PositiveFloat = 4.0  # Hz
    amplitude: float = Field(14.0, ge=0.0)  # degC; with CTE 0.01 that is +-14 % size change
    voxel_size: PositiveFloat = 0.01  # m, lattice pitch
    gravity: float = Field(9.81, ge=0.0)  # m/s^2 along -z
    floor: bool = True
    collisions: bool = False
    direction_deg: float = 0.0  # directed travel: heading in the x-y plane, degrees from +x
    record_every: PositiveFloat = 0.02  # s of simulated time between trace samples

    @model_validator(mode="after")
    def _settle_before_end(self) -> TaskConfig:
        if self.settle_time >= self.sim_time:
            raise ValueError(f"settle_time ({self.settle_time}) must be less than sim_time ({self.sim_time})")
        return self


class SimConfig(_Frozen):
    """Engine settings that every scene of the run gets."""

    dt_frac: PositiveFloat = 0.9
    dt_rule: Literal["safe", "reference"] = "safe"


class RunConfig(_Frozen):
    """Everything that defines an evolution run; with the seed, a run is reproducible."""

    name: str = "run"
    seed: NonNegativeInt = 1
    grid: GridConfig = GridConfig()
    palette: PaletteConfig = PaletteConfig()
    cppn: CppnConfig = CppnConfig()
    decoder: DecoderConfig = DecoderConfig()
    algorithm: Literal["afpo", "nsga2", "mu_plus_lambda"] = "afpo"
    population: PositiveInt = 15
    newcomers: NonNegativeInt = 1  # random individuals added per generation (AFPO only)
    generations: NonNegativeInt = 1000  # breeding steps after generation 0
    max_evaluations: PositiveInt | None = None  # stop breeding once this many individuals were evaluated
    objectives: tuple[ObjectiveName, ...] = ("fitness", "age")
    mutation: MutationConfig = MutationConfig()
    task: TaskConfig = TaskConfig()
    sim: SimConfig = SimConfig()
    fragility_threshold: PositiveFloat = 0.2  # relative fitness change at half dt that flags fragility
    reevaluate_best: bool = True  # re-evaluate each new best at half the time step
    fragility_selection: Literal["none", "objective", "min_fitness"] = "none"
    workers: PositiveInt = 2  # hint for local runs and `voxevo up`

    @model_validator(mode="after")
    def _check_objectives(self) -> RunConfig:
        if not self.objectives or self.objectives[0] != "fitness":
            raise ValueError("objectives: the first objective must be 'fitness'")
        if len(set(self.objectives)) != len(self.objectives):
            raise ValueError("objectives: each objective may appear only once")
        if self.algorithm == "afpo" and "age" not in self.objectives:
            raise ValueError("objectives: AFPO needs 'age' among its objectives")
        if "fragility" in self.objectives and self.fragility_selection != "objective":
            raise ValueError("objectives: 'fragility' needs fragility_selection: objective")
        if self.fragility_selection == "objective" and "fragility" not in self.objectives:
            raise ValueError("objectives: fragility_selection 'objective' needs 'fragility' in objectives")
        return self

    @property
    def objective_maximise(self) -> tuple[bool, ...]:
        """Whether each configured objective is maximised, in order."""
        return tuple(OBJECTIVE_MAXIMISE[name] for name in self.objectives)


def _format_errors(exc: ValidationError) -> list[str]:
    lines = []
    for err in exc.errors():
        loc = ".".join(str(part) for part in err["loc"])
        msg = err["msg"].removeprefix("Value error, ")
        lines.append(f"{loc}: {msg}" if loc else msg)
    return lines


def _read_source(source: Path | str | dict[str, Any]) -> tuple[Any, str | None]:
    """Returns (parsed data, file name or None) for a path, YAML text or dict."""
    if isinstance(source, dict):
        return source, None
    if isinstance(source, Path) or ("\n" not in source and source.endswith((".yaml", ".yml"))):
        path = Path(source)
        try:
            text = path.read_text()
        except OSError as exc:
            raise ConfigError(f"{path}: cannot read config: {exc.strerror}", source=str(path)) from exc
        return _parse_yaml(text, str(path)), str(path)
    return _parse_yaml(source, None), None


def _parse_yaml(text: str, name: str | None) -> Any:
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        where = f"{name}: " if name else ""
        raise ConfigError(f"{where}invalid YAML: {exc}", source=name) from exc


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
    try:
        return RunConfig.model_validate(data)
    except ValidationError as exc:
        errors = _format_errors(exc)
        where = f"{name}: " if name else ""
        raise ConfigError(where + "; ".join(errors), errors=errors, source=name) from None
