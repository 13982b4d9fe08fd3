"""Provides the pydantic request and response models of the REST API (kept apart from the store's rows)."""

from __future__ import annotations

import json
import math
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator
from pydantic.config import JsonDict

from evolution import yamlsafe
from evolution.result import EvalResult
from evolution.status import EvalStatus, ResultStatusName, StatusName
from server.store import JobKind, JobStatus, RenderStatus, RunStatus

WorkerId = Field(min_length=1, max_length=200, pattern=r"^[\w.:@/-]+$")
Token = Field(min_length=1, max_length=64)
TEXT_LIMIT = 4000
INT64_MAX = 2**63 - 1  # SQLite's integers; larger ones would overflow on the way in
ID_MAX = 2**53 - 1  # ids and offsets: JSON-safe integers (exact in every client's doubles)
Id = Annotated[int, Field(ge=1, le=ID_MAX)]
MAX_DEPTH = 32  # nesting of any JSON or YAML a client sends (a run config needs 4)
MAX_NODES = 200_000  # values in one body, counted with repeats (YAML aliases can multiply them)


class BadInput(ValueError):
    """A request body that is not plain, finite, shallow data; the message names the field path."""


class _In(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class ErrorOut(BaseModel):
    """Every error answer: one line naming the field (dotted path) and the problem."""

    detail: str


def check_plain(data: Any, where: str = "body", ints: bool = True) -> Any:
    """Refuse what JSON and YAML can carry but a request must not: nesting deeper than MAX_DEPTH,
    more than MAX_NODES values, non-finite numbers, integers outside 64 bits, keys that are not
    strings, and text that is not valid Unicode (lone surrogates). With `ints` False, integers of any
    size pass (a request model bounds the ones it stores in columns; free-form values stay JSON text).

    Returns:
        `data`, unchanged.

    Raises:
        BadInput: naming the path of the first offending value, e.g. "body.reports.0.fitness: ...".
    """
    stack: list[tuple[Any, str, int]] = [(data, where, 0)]
    nodes = 0
    while stack:
        value, path, depth = stack.pop()
        nodes += 1
        if nodes > MAX_NODES:
            raise BadInput(f"{where}: more than {MAX_NODES} values")
        if isinstance(value, bool) or value is None:
            continue
        if isinstance(value, float):
            if not math.isfinite(value):
                raise BadInput(f"{path}: {value} is not a finite number")
        elif isinstance(value, int):
            if ints and not -INT64_MAX - 1 <= value <= INT64_MAX:
                raise BadInput(f"{path}: {value} is outside the 64-bit integer range")
        elif isinstance(value, str):
            _check_text(value, path)
        elif isinstance(value, (dict, list)):
            if depth >= MAX_DEPTH:
                raise BadInput(f"{path}: nested deeper than {MAX_DEPTH} levels")
            items = value.items() if isinstance(value, dict) else enumerate(value)
            for key, item in items:
                if isinstance(value, dict):
                    if not isinstance(key, str):
                        raise BadInput(f"{path}: key {key!r} is not a string")
                    _check_text(key, path)
                stack.append((item, f"{path}.{key}", depth + 1))
        else:
            raise BadInput(f"{path}: a {type(value).__name__} is not plain data")
    return data


def _check_text(text: str, path: str) -> None:
    if not text.isascii():
        try:
            text.encode("utf-8")
        except UnicodeEncodeError as exc:
            raise BadInput(f"{path}: not valid Unicode text ({exc.reason} at {exc.start})") from None


def parse_json(raw: bytes, where: str = "body", ints: bool = True) -> Any:
    """Parse a JSON body strictly: UTF-8 only, no NaN or Infinity, bounded nesting (check_plain).

    Raises:
        BadInput: the body is not such JSON; the message names `where` and what is wrong.
    """
    text = decode_utf8(raw, where)
    try:
        data = json.loads(text)  # NaN and Infinity parse here, and check_plain refuses them by path
    except json.JSONDecodeError as exc:
        raise BadInput(f"{where}: invalid JSON: {exc}") from None
    except RecursionError:
        raise BadInput(f"{where}: nested deeper than {MAX_DEPTH} levels") from None
    return check_plain(data, where, ints)


def decode_utf8(raw: bytes, where: str = "body") -> str:
    """The body as text, refusing anything that is not UTF-8."""
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        byte = raw[exc.start]
        raise BadInput(f"{where}: not UTF-8 text (byte 0x{byte:02x} at offset {exc.start})") from None


def parse_yaml(text: str, where: str = "config") -> Any:
    """Parse YAML text safely (plain data only) with the same bounds as parse_json.

    The text is a document, never a file name: nothing is read from disk. Nesting, size and finite
    numbers are checked by evolution.yamlsafe (on the event stream, before anything is built).

    Raises:
        BadInput: invalid YAML, or data yamlsafe or check_plain refuses.
    """
    try:
        data = yamlsafe.parse_yaml(text, where)
    except yamlsafe.YamlInputError as exc:
        raise BadInput(str(exc)) from None
    return check_plain(data, where)


# -- runs --------------------------------------------------------------------------------------------


class RunCreate(_In):
    """A run to start: its config as a JSON object or as YAML text (exactly one of them)."""

    config: dict[str, Any] | None = None
    config_yaml: str | None = Field(None, max_length=256 * 1024)
    name: str | None = Field(None, max_length=200)

    @model_validator(mode="after")
    def _one_config(self) -> RunCreate:
        if (self.config is None) == (self.config_yaml is None):
            raise ValueError("give exactly one of config (JSON object) or config_yaml (YAML text)")
        return self


class RunProgress(BaseModel):
    """How far a run has got."""

    generation: int = Field(description="the generation being evaluated (or the last one, once bred)")
    generations: int = Field(description="the last generation of the budget")
    evaluations_done: int
    evaluations_total: int = Field(description="individuals so far plus an estimate for the generations left")
    jobs_queued: int
    jobs_leased: int
    jobs_failed: int
    best_fitness: float | None
    best_individual_id: int | None
    fragile: int = Field(description="re-evaluated individuals whose fitness changed too much at half dt")
    failed: int = Field(0, description="individuals whose evaluation failed for good (no fitness)")


class RunPublic(BaseModel):
    """A run with its status and progress."""

    id: int
    name: str
    status: RunStatus
    seed: int
    error: str | None
    created_at: float
    updated_at: float
    finished_at: float | None
    progress: RunProgress
    warning: str | None = Field(None, description="what the status alone does not say: failed individuals")
    fitness_unit: str = Field(description="what the run's fitness is measured in (its task's unit), e.g. "
                                          "voxel lengths")
    config: dict[str, Any] | None = None


class RunsPublic(BaseModel):
    """A page of runs."""

    data: list[RunPublic]
    count: int


class GenerationStats(BaseModel):
    """Statistics over one generation's candidates."""

    generation: int
    candidates: int = Field(description="the generation's individuals: those carried over from the last "
                                        "generation and the new ones")
    new: int = Field(0, description="candidates born in this generation (children and newcomers): summed "
                                    "over the generations, the run's evaluations")
    evaluated: int = Field(description="candidates with a result, carried-over ones included")
    selected: int = Field(description="candidates kept as the generation's population")
    best: float | None
    median: float | None
    mean: float | None
    invalid: int
    diverged: int
    failed: int
    worst: float | None = Field(None, description="the lowest fitness of the evaluated candidates")
    q1: float | None = Field(None, description="the lower quartile of their fitness (inclusive method)")
    q3: float | None = Field(None, description="the upper quartile of their fitness (inclusive method)")


class GenerationsPublic(BaseModel):
    """Per-generation statistics of a run."""

    data: list[GenerationStats]
    count: int


class ArchiveCellPublic(BaseModel):
    """One filled cell of a MAP-Elites archive and the elite that holds it."""

    cell: int = Field(description="the flat cell index, row-major: index[0] * bins[1] + index[1]")
    index: list[int] = Field(description="the cell's position along each descriptor axis, from 0")
    individual_id: int = Field(description="the elite's stored id (GET /individuals/{id})")
    local_id: int = Field(description="the id evolution gave it within its run")
    born: int
    fitness: float
    descriptors: dict[str, float] = Field(description="the elite's value of each axis' descriptor, by name")
    n_voxels: int | None = Field(description="voxels of its body (what breeding measured)")
    n_soft: int | None
    n_stiff: int | None
    n_muscle_pos: int | None
    n_muscle_neg: int | None


class ArchivePublic(BaseModel):
    """A MAP-Elites run's latest archive: the grid over two morphology descriptors and its elites."""

    run_id: int
    generation: int | None = Field(
        description="the generation whose selection this archive is; None before generation 0 is bred")
    descriptors: list[str] = Field(description="the descriptor along each axis (evolution.descriptors)")
    bins: list[int] = Field(description="cells along each axis")
    ranges: list[list[float]] = Field(description="(low, high) of each axis' descriptor values")
    cells: int = Field(description="cells of the whole grid, bins[0] * bins[1]")
    filled: int = Field(description="cells holding an elite")
    coverage: float = Field(description="filled / cells")
    qd_score: float = Field(description="the sum of the elites' fitnesses (0 for an empty archive)")
    fitness_unit: str = Field(description="what fitness is measured in, e.g. voxel lengths")
    data: list[ArchiveCellPublic] = Field(description="one entry per filled cell, by cell")
    count: int


# -- individuals -------------------------------------------------------------------------------------


class IndividualPublic(BaseModel):
    """One individual; `genome` and `grid` only in the single-individual view."""

    id: int
    run_id: int
    local_id: int = Field(description="the id evolution gave it within its run")
    born: int
    age: int
    parent_ids: list[int] = Field(description="stored ids of the parents")
    variation: str
    status: Literal["pending", StatusName]  # PENDING: not evaluated yet
    fitness: float | None
    fitness_half: float | None = Field(description="fitness re-evaluated at half the time step, if any")
    fragile: bool | None
    objectives: dict[str, Any] | None
    metrics: dict[str, Any] | None
    error: str | None
    reused_from: int | None = Field(
        description="the individual whose identical phenotype's evaluation it shares"
    )
    worker_id: str | None
    eval_wall_s: float | None
    genome: dict[str, Any] | None = None
    grid: list | None = Field(None, description="decoded (X, Y, Z) material grid, 0 empty")


class IndividualsPublic(BaseModel):
    """A list of individuals."""

    data: list[IndividualPublic]
    count: int


class LineageNode(BaseModel):
    """One ancestor, `depth` generations of descent away from the individual asked about."""

    id: int
    local_id: int
    born: int
    depth: int
    parent_ids: list[int]
    variation: str
    status: str
    fitness: float | None


class LineagePublic(BaseModel):
    """An individual and its ancestors back to generation 0, nearest first."""

    data: list[LineageNode]
    count: int


# -- jobs --------------------------------------------------------------------------------------------


class JobClaim(_In):
    """A worker asks for up to `limit` jobs."""

    worker_id: str = WorkerId
    limit: int = Field(1, ge=1, le=1024)
    wait_s: float = Field(
        0.0, ge=0, le=60, allow_inf_nan=False, strict=True,
        description="when no job is queued, wait up to this long for one before answering (capped by "
                    "the server's max_claim_wait_s)")


class RenderSpec(BaseModel):
    """The video a render job makes."""

    video_id: int
    width: int
    height: int
    fps: float
    duration: float = Field(description="simulated seconds")
    stored_fitness: float | None = Field(description="the individual's stored fitness, to compare")


class TrajectorySpec(BaseModel):
    """The replay trajectory a render job records instead of a video (for the dashboard's 3D viewer)."""

    format: Literal["trajectory"] = "trajectory"
    trajectory_id: int
    fps: float
    duration: float = Field(description="simulated seconds")
    stored_fitness: float | None = Field(description="the individual's stored fitness, to compare")


class JobPayload(BaseModel):
    """Everything needed to evaluate (and later replay) one job."""

    config: dict[str, Any] = Field(description="the run's effective config")
    genome: dict[str, Any]
    dt_scale: float
    kind: JobKind
    render: RenderSpec | TrajectorySpec | None = Field(
        None, description="render jobs: the video to make, or the trajectory to record"
    )
    cost: float | None = Field(
        None,
        description="the individual's estimated evaluation work at dt_scale 1 [voxel-steps] (its body's "
        "evolution.decode.evaluation_cost); a worker's wall-time limit grows with it; null: not known",
    )


class JobPublic(BaseModel):
    """A leased job."""

    id: int
    run_id: int
    individual_id: int
    local_id: int
    attempts: int
    lease_token: str
    lease_until: float
    payload: JobPayload


class JobsClaimed(BaseModel):
    """The jobs leased by one claim (possibly none)."""

    data: list[JobPublic]
    count: int
    lease_s: float


class LeaseIn(_In):
    """One lease a worker holds."""

    job_id: Id
    lease_token: str = Token


class HeartbeatIn(_In):
    """Extend the leases a worker holds."""

    worker_id: str = WorkerId
    leases: list[LeaseIn] = Field(max_length=2048)


class HeartbeatOut(BaseModel):
    """Which leases were extended and which are lost."""

    held: list[int]
    lost: list[int]
    lease_s: float


class WorkerPublic(BaseModel):
    """A worker this server process heard from lately: a claim or a heartbeat."""

    worker_id: str
    seen_s: float = Field(description="seconds since its last claim or heartbeat")
    connected_s: float = Field(
        description="seconds since this server process first heard from it (without a silence over within_s)"
    )
    job_ids: list[int] = Field(
        description="the jobs it held when last heard from (its claim's answer, or the leases its heartbeat kept); "
        "empty: idle"
    )


class WorkersPublic(BaseModel):
    """The workers connected to this server process, most recently heard first."""

    data: list[WorkerPublic] = Field(description="up to 100 of them")
    count: int = Field(description="how many are connected in all")
    within_s: float = Field(description="a worker counts as connected when heard from within this (the lease time)")


class ReleaseIn(_In):
    """Give leased jobs back unevaluated."""

    worker_id: str = WorkerId
    leases: list[LeaseIn] = Field(max_length=2048)


class ReleaseOut(BaseModel):
    """The jobs that went back to the queue."""

    released: list[int]


# `fitness` is required (a number) when `status` is "ok": stated in the schema too, for clients and tests.
_OK_HAS_FITNESS: JsonDict = {
    "if": {"properties": {"status": {"const": EvalStatus.OK.value}}, "required": ["status"]},
    "then": {"properties": {"fitness": {"type": "number"}}, "required": ["fitness"]},
}


class _OutcomeFields(_In):
    model_config = ConfigDict(json_schema_extra=_OK_HAS_FITNESS)

    status: ResultStatusName
    fitness: float | None = Field(None, allow_inf_nan=False, strict=True)  # strict: false is no 0.0
    objectives: dict[str, Annotated[float, Field(strict=True)]] = Field(default_factory=dict, max_length=64)
    metrics: dict[str, Any] = Field(default_factory=dict, max_length=256)
    reason: str | None = Field(None, max_length=TEXT_LIMIT)
    wall_s: float | None = Field(None, ge=0.0, allow_inf_nan=False, strict=True)

    @model_validator(mode="after")
    def _ok_has_fitness(self) -> _OutcomeFields:
        if self.status == EvalStatus.OK and self.fitness is None:
            raise ValueError("fitness: required when status is 'ok'")
        return self

    def result(self) -> EvalResult:
        """The evaluation result this entry carries (the store records it as it is)."""
        return EvalResult(EvalStatus(self.status), self.fitness, dict(self.objectives), dict(self.metrics),
                          self.reason, self.wall_s)


class JobResultIn(_OutcomeFields):
    """A worker's result for one job it holds."""

    worker_id: str = WorkerId
    lease_token: str = Token


class JobFailureIn(_In):
    """A worker could not evaluate a job it holds."""

    worker_id: str = WorkerId
    lease_token: str = Token
    error: str = Field(min_length=1, max_length=TEXT_LIMIT)


class JobReport(_OutcomeFields):
    """One entry of a batch report: a result, or with status 'failed' a failed attempt (`reason`)."""

    job_id: Id
    lease_token: str = Token
    status: StatusName  # type: ignore[assignment]


class JobReportsIn(_In):
    """Results and failures for several held jobs, recorded in one transaction."""

    worker_id: str = WorkerId
    reports: list[JobReport] = Field(min_length=1, max_length=2048)


class JobAnswer(BaseModel):
    """What became of one report."""

    job_id: int
    accepted: bool
    detail: str | None = None


class JobAnswers(BaseModel):
    """Answers to a batch report, in order."""

    data: list[JobAnswer]
    count: int


class JobAck(BaseModel):
    """A recorded result or failure."""

    job_id: int
    status: JobStatus


class VideoPublic(BaseModel):
    """A requested video that is not ready yet (or failed)."""

    id: int
    individual_id: int
    status: RenderStatus
    width: int
    height: int
    fps: float
    duration: float
    job_id: int | None
    error: str | None
    retry_after_s: float | None = None


class VideoAck(BaseModel):
    """An uploaded video, recorded."""

    video_id: int
    job_id: int
    bytes: int
    status: RenderStatus


class TrajectoryPublic(BaseModel):
    """A requested replay trajectory's state (its data is GET .../trajectory once ready)."""

    id: int
    individual_id: int
    status: RenderStatus
    fps: float
    duration: float
    frames: int | None
    bytes: int | None
    fitness: float | None = Field(description="the fitness the replay gave")
    job_id: int | None
    error: str | None
    retry_after_s: float | None = None


class TrajectoryAck(BaseModel):
    """An uploaded trajectory, recorded."""

    trajectory_id: int
    job_id: int
    bytes: int
    frames: int
    status: RenderStatus


class Health(BaseModel):
    """The service is up."""

    status: Literal["ok"] = "ok"
    version: str
    runs: int
    token_required: bool
