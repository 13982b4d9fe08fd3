"""Provides Simulation (step a scene, read its state), simulate() and SimResult."""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numba
import numpy as np

from engine.builder import (
    Model,
    State,
    build_model,
    initial_state,
    lattice_neighbours,
    phase_table,
    wide_link_state,
)
from engine.drivers import ENERGY_GROWTH, NON_FINITE, OK, RUNAWAY, STRAIN_LIMIT, _advance, literal_entry
from engine.errors import SceneError
from engine.layout import (
    F_ALL,
    F_COLLIDE,
    F_CONTACT_PASS,
    F_DRAG,
    F_FIXED,
    F_LINK_PASS,
    F_LOADS,
    F_POISSON,
    F_THERMAL,
    F_VOXEL_PASS,
    F_WIDE_LINKS,
    LF_FAILED,
    LS_COLS_FULL,
    MV_INERTIA,
    MV_INV_INERTIA,
    MV_INV_MASS,
    MV_MASS,
    RB_CHECK,
    VE_COLS,
)
from engine.scene import Scene
from engine.timestep import step_warning

MAX_STEPS = 1_000_000  # hard cap when a run is bounded only by a stop formula
CHECK_EVERY = 16  # steps between divergence checks
STRAIN_LIMIT_DEFAULT = 10.0  # |engineering strain| beyond which a run has diverged
PARALLEL_MIN_VOXELS = 1000  # below this, one thread beats the cost of waking a second each step

class SimStatus(StrEnum):
    """How a run stands or ended; a StrEnum, so a member equals its string ("ok" == SimStatus.OK)."""

    OK = "ok"  # ran (so far) without diverging
    DIVERGED = "diverged"  # stopped by a divergence check: `reason` says which and where


REASONS = {
    NON_FINITE: "non-finite state",
    STRAIN_LIMIT: "link strain beyond the limit",
    RUNAWAY: "a voxel moved more than a quarter voxel in one step",
    ENERGY_GROWTH: "kinetic energy grew beyond what gravity and the initial motion can supply",
}


@dataclass
class Trace:
    """Samples of a run: t (T,) s, com (T, 3) m, kinetic_energy (T,) J; optionally the full state."""

    # each a list while a run records, an array after as_arrays()
    t: Any = field(default_factory=list)
    com: Any = field(default_factory=list)
    kinetic_energy: Any = field(default_factory=list)
    positions: Any = None
    orientations: Any = None

    def as_arrays(self) -> Trace:
        return Trace(
            np.asarray(self.t, float), np.asarray(self.com, float).reshape(-1, 3),
            np.asarray(self.kinetic_energy, float),
            None if self.positions is None else np.asarray(self.positions),
            None if self.orientations is None else np.asarray(self.orientations),
        )


@dataclass
class SimResult:
    """What a run produced. Arrays are in the order of `voxels`."""

    status: SimStatus
    reason: str | None
    steps: int
    time: float  # s
    dt: float  # s
    voxels: np.ndarray  # (n, 3) int lattice index
    final_positions: np.ndarray  # (n, 3) m
    final_orientations: np.ndarray  # (n, 4) (w, x, y, z)
    trace: Trace
    wall_seconds: float
    diverged_voxel: list | None = None  # lattice index of the voxel that diverged
    dt_reference: float | None = None
    retries: list = field(default_factory=list)  # dt fractions tried before this result
    warnings: list = field(default_factory=list)
    failed_links: int = 0  # links broken past their material's failure strain (section 12)
    failure: str | None = None  # what failed, in words (None if no link failed)

    @property
    def ok(self) -> bool:
        return self.status == SimStatus.OK

    def to_json(self) -> dict:
        """The JSON document `voxevo simulate` writes (keys documented in the README)."""
        tr = self.trace
        return {
            "status": self.status, "reason": self.reason, "steps": int(self.steps), "time": float(self.time),
            "dt": float(self.dt), "dt_reference": self.dt_reference,
            "voxels": np.asarray(self.voxels).tolist(),
            "final_positions": _finite_list(self.final_positions),
            "final_orientations": _finite_list(self.final_orientations),
            "trace": {"t": _finite_list(tr.t), "com": _finite_list(tr.com),
                      "kinetic_energy": _finite_list(tr.kinetic_energy)},
            "wall_seconds": float(self.wall_seconds),
            "diverged_voxel": self.diverged_voxel, "retries": self.retries, "warnings": self.warnings,
            "failed_links": int(self.failed_links), "failure": self.failure,
        }


def _finite_list(a) -> list:
    """A JSON-safe list: non-finite numbers become None (JSON has no NaN)."""
    arr = np.asarray(a, float)
    out = arr.tolist()
    if np.isfinite(arr).all():
        return out
    cells = arr.astype(object)
    cells[~np.isfinite(arr)] = None
    return cells.tolist()


class Simulation:
    """A scene being simulated: build once, then step and read state.

    Args:
        scene: the scene (validated here).
        dt: an explicit time step (s); default: the scene's dt rule times its dt_frac.
        strain_limit: |strain| past which the run is declared diverged.
        parallel: run each step's loops on all Numba threads; default: for scenes of
            PARALLEL_MIN_VOXELS voxels or more.
    """

    def __init__(self, scene: Scene, dt: float | None = None, strain_limit: float = STRAIN_LIMIT_DEFAULT,
                 parallel: bool | None = None):
        self.scene = scene
        self.model: Model = build_model(scene, dt=dt)
        if dt is None:  # the scene's own step: say so if it is past the safe limit
            _note_step(scene, self.model)
        self.state: State = initial_state(self.model)
        self.steps = 0
        self.strain_limit = float(strain_limit)
        self.status = SimStatus.OK
        self.reason: str | None = None
        self.diverged_voxel: list | None = None
        if parallel is None:
            parallel = self.model.n_voxels >= PARALLEL_MIN_VOXELS
        self.parallel = parallel
        self._features = self.model.features
        self._entry: tuple[tuple, Any] | None = None  # (key, the driver compiled for these features)
        mv = self.model.mat_voxel[self.model.voxel_mat]
        self._mass = mv[:, MV_MASS]
        self._inv_mass = mv[:, MV_INV_MASS]
        self._inertia = mv[:, MV_INERTIA]
        self._inv_inertia = mv[:, MV_INV_INERTIA]

    # --- features --------------------------------------------------------------------------------
    @property
    def features(self) -> int:
        """The feature bits (layout.F_*) the step is compiled for: the scene's own by default."""
        return self._features

    @features.setter
    def features(self, bits: int) -> None:
        """Compiles features into the step, e.g. F_LOADS before loads are set. Adding a feature the
        scene leaves inert (a load of zero, a floor far below) changes no result, only speed."""
        bits = int(bits)
        if bits & ~F_ALL:
            raise SceneError(f"unknown feature bits {bits & ~F_ALL:#x}")
        m, s = self.model, self.state
        if bits & (F_FIXED | F_LOADS) and m.voxel_ext.shape[0] == 0:  # left empty by the builder
            self.model = m = m._replace(voxel_ext=np.zeros((m.n_voxels, VE_COLS)))
        if bits & F_COLLIDE and s.voxel_col.shape[0] == 0:
            self.state = s = s._replace(voxel_col=np.zeros((m.n_voxels, 3)))
        if bits & F_DRAG and m.voxel_nbr.shape[0] == 0:  # the drag mesh's tables
            self.model = m = m._replace(voxel_nbr=lattice_neighbours(m.voxel_index))
            self.state = s = s._replace(voxel_corner=np.zeros((m.n_voxels, 8, 3)))
        if bits & F_POISSON and s.voxel_pstrain.shape[0] == 0:
            self.state = s = s._replace(voxel_pstrain=np.zeros((m.n_voxels, 3)))
        if bits & F_WIDE_LINKS and s.link_state.shape[1] < LS_COLS_FULL:  # volume effects, plasticity
            self.state = s = s._replace(link_state=wide_link_state(m, s.link_state))
        if bits & F_THERMAL and m.voxel_phase.shape[0] == 0:  # the actuation tables, left empty too
            phases = phase_table(self.scene, m.voxel_index)
            self.model = m._replace(voxel_phase=phases)
            self.state = s._replace(voxel_len=np.ones(m.n_voxels, np.float32))
        self._features = bits

    # --- state -----------------------------------------------------------------------------------
    @property
    def dt(self) -> float:
        return self.model.dt

    @property
    def time(self) -> float:
        return self.steps * self.model.dt

    @property
    def voxel_index(self) -> np.ndarray:
        return self.model.voxel_index

    @property
    def voxel_material(self) -> np.ndarray:
        """(n_voxels,) the scene's palette index (1-based) of each voxel, from the grid: the model's
        voxel_mat indexes the builder's palette, one material per modulus with voxel_stiffness."""
        i = self.model.voxel_index
        return np.asarray(self.scene.grid)[i[:, 0], i[:, 1], i[:, 2]].astype(self.model.voxel_mat.dtype)

    @property
    def positions(self) -> np.ndarray:
        return self.state.voxel_pos

    @property
    def orientations(self) -> np.ndarray:
        return self.state.voxel_q

    @property
    def velocities(self) -> np.ndarray:
        return self.state.voxel_mom * self._inv_mass[:, None]

    @property
    def angular_velocities(self) -> np.ndarray:
        return self.state.voxel_ang * self._inv_inertia[:, None]

    @property
    def masses(self) -> np.ndarray:
        return self._mass

    def com(self) -> np.ndarray:
        """Mass-weighted centre of mass (3,), m."""
        return (self._mass[:, None] * self.state.voxel_pos).sum(axis=0) / self._mass.sum()

    def kinetic_energy(self) -> float:
        """Translational plus rotational kinetic energy, J."""
        s = self.state
        lin = 0.5 * (self._inv_mass * (s.voxel_mom**2).sum(axis=1)).sum()
        rot = 0.5 * (self._inv_inertia * (s.voxel_ang**2).sum(axis=1)).sum()
        return float(lin + rot)

    def set_motion(self, velocity=None, angular_velocity=None) -> None:
        """Sets voxel velocities (m/s) and/or angular velocities (rad/s): (3,) for all or (n, 3).

        Before the first step this is the initial condition; later it is an outside source of
        energy, so the kinetic-energy budget check is switched off for the rest of the run.
        """
        if self.steps > 0:
            self.state.robot_budget[0, RB_CHECK] = 0.0
        if velocity is not None:
            self.state.voxel_mom[:] = np.broadcast_to(velocity, (self.model.n_voxels, 3)) * self._mass[:, None]
        if angular_velocity is not None:
            self.state.voxel_ang[:] = (np.broadcast_to(angular_velocity, (self.model.n_voxels, 3))
                                       * self._inertia[:, None])

    @property
    def failed_links(self) -> int:
        """Links broken so far (stretched past their material's failure strain, section 12)."""
        return int(np.count_nonzero(self.state.link_flags & LF_FAILED))

    def momentum(self) -> tuple[np.ndarray, np.ndarray]:
        """Total linear momentum (3,) and angular momentum about the origin (3,) incl. voxel spins."""
        p = self.state.voxel_mom
        return p.sum(axis=0), (np.cross(self.state.voxel_pos, p) + self.state.voxel_ang).sum(axis=0)

    def set_force(self, voxel: int, force) -> None:
        """Sets the external global force (N) on voxel `voxel` (an index into the arrays).

        A load is a source of energy, so the kinetic-energy budget check is switched off.
        """
        self.features |= F_LOADS
        self.model.voxel_ext[voxel, 0:3] = force
        self.state.robot_budget[0, RB_CHECK] = 0.0

    # --- stepping --------------------------------------------------------------------------------
    def step(self, n: int = 1) -> bool:
        """Advances n steps; returns False (and stops) if the run diverged."""
        if self.status != SimStatus.OK:
            return False
        # Small scenes run the same parallel-compiled passes on one thread: waking a second thread
        # every step costs more than it saves, and Numba's parfor lowering (arrays known not to
        # alias) makes these passes about 3x faster than plain serial loops.
        threads = numba.get_num_threads()
        if not self.parallel:
            numba.set_num_threads(1)
        try:
            args = (1 if self.features & F_POISSON else None, 1 if self.features & F_DRAG else None, int(n),
                    self.steps, CHECK_EVERY, self.strain_limit, self.model, self.state)
            done, code, bad = self._driver(args)(*self.pass_features, *args)
        finally:
            numba.set_num_threads(threads)
        self.steps += int(done)
        if code != OK:
            self.status = SimStatus.DIVERGED
            self.reason, self.diverged_voxel = divergence(code, bad, self.model.voxel_index, self.time)
            return False
        return True

    @property
    def pass_features(self) -> tuple[int, int, int]:
        """The feature bits each pass of the driver is compiled for: links, contacts, voxels."""
        f = self.features
        return f & F_LINK_PASS, f & F_CONTACT_PASS, f & F_VOXEL_PASS

    def _driver(self, args: tuple):
        """The step driver compiled for this scene's features (kept: Numba's literal dispatch would
        re-type it on every call)."""
        key = (self.features, id(self.model), id(self.state))
        if self._entry is None or self._entry[0] != key:
            self._entry = (key, literal_entry(_advance, self.pass_features + args, 3))
        return self._entry[1]

    def run(self, time: float | None = None, steps: int | None = None, record_every: float | None = None,
            record_state: bool = False) -> SimResult:
        """Runs to a time or step count (default: the scene's stop condition) and returns the result.

        Args:
            time: simulated seconds to run from now.
            steps: number of steps to run from now (exclusive with time).
            record_every: sample the trace every this many simulated seconds.
            record_state: keep positions and orientations at every sample.
        """
        n_steps = self._resolve_steps(time, steps)
        every = max(1, n_steps if not record_every else int(round(record_every / self.dt)))
        trace = Trace(positions=[] if record_state else None, orientations=[] if record_state else None)
        start = _time.perf_counter()
        self._sample(trace)
        formula = self.scene.stop_formula if time is None and steps is None else None
        target = self.steps + n_steps
        while self.steps < target:
            chunk = min(every - self.steps % every, target - self.steps)
            if formula is not None:
                chunk = min(chunk, 1000)
            if not self.step(chunk):
                break
            at_sample = self.steps % every == 0 or self.steps == target
            if at_sample:
                self._sample(trace)
            if formula is not None and formula(self.time, *self.com()) > 0:
                if not at_sample:
                    self._sample(trace)
                break
        if self.status != SimStatus.OK or (trace.t and trace.t[-1] != self.time):
            self._sample(trace)
        return self._result(trace, _time.perf_counter() - start)

    def _resolve_steps(self, time, steps) -> int:
        if time is not None and steps is not None:
            raise SceneError("give either time or steps, not both")
        if time is None and steps is None:
            return scene_steps(self.scene, self.dt)
        if steps is not None:
            if steps < 0:
                raise SceneError(f"steps = {steps} must be >= 0")
            return int(steps)
        return time_steps(time, self.dt)

    def _sample(self, trace: Trace) -> None:
        trace.t.append(self.time)
        trace.com.append(self.com())
        trace.kinetic_energy.append(self.kinetic_energy())
        if trace.positions is not None:
            trace.positions.append(self.state.voxel_pos.copy())
            trace.orientations.append(self.state.voxel_q.copy())

    def _result(self, trace: Trace, wall: float) -> SimResult:
        return SimResult(
            status=self.status, reason=self.reason, steps=self.steps, time=self.time, dt=self.dt,
            voxels=self.model.voxel_index.copy(), final_positions=self.state.voxel_pos.copy(),
            final_orientations=self.state.voxel_q.copy(), trace=trace.as_arrays(), wall_seconds=wall,
            diverged_voxel=self.diverged_voxel, dt_reference=self.model.dt_reference,
            warnings=list(self.scene.warnings),
            **failure_report(self.state.link_flags, self.model.link_ends, self.model.voxel_index, self.time),
        )


def divergence(code: int, voxel: int, voxel_index: np.ndarray, time: float) -> tuple[str, list | None]:
    """SimResult's reason and diverged_voxel for the drivers' divergence `code` at `voxel` (an index
    into voxel_index, the robot's lattice indices; -1: none) at `time` (s)."""
    where = [int(v) for v in voxel_index[voxel]] if voxel >= 0 else None
    return f"{REASONS[int(code)]} at t = {time:.6g} s, voxel {where}", where


def time_steps(time: float, dt: float) -> int:
    """Steps needed to cover `time` seconds."""
    if time is None or not (time >= 0 and math.isfinite(time)):
        raise SceneError(f"time = {time!r} must be a finite number >= 0")
    return int(math.ceil(time / dt - 1e-9))


def scene_steps(scene: Scene, dt: float) -> int:
    """Steps of the scene's own stop condition: the earlier of its stop time and step limit."""
    limits = []
    if scene.stop_time is not None:
        limits.append(time_steps(scene.stop_time, dt))
    if scene.stop_steps is not None:
        limits.append(int(scene.stop_steps))
    if limits:
        return min(limits)
    if scene.stop_formula is None:
        raise SceneError(f"scene '{scene.name}' has no stop condition: give time or steps")
    return MAX_STEPS


def failure_report(link_flags: np.ndarray, link_ends: np.ndarray, voxel_index: np.ndarray, time: float) -> dict:
    """SimResult's failed_links and failure for one robot's links (link_ends index voxel_index)."""
    failed = np.nonzero(link_flags & LF_FAILED)[0]
    if len(failed) == 0:
        return {"failed_links": 0, "failure": None}
    first = [[int(v) for v in voxel_index[link_ends[failed[0], e]]] for e in (0, 1)]
    more = f" and {len(failed) - 1} more" if len(failed) > 1 else ""
    return {"failed_links": int(len(failed)),
            "failure": (f"{len(failed)} of {len(link_flags)} links failed by t = {time:.6g} s (stretched past "
                        f"their material's failure strain; a failed link carries no force): the link "
                        f"between voxels {first[0]} and {first[1]}{more}")}


def _note_step(scene: Scene, model: Model) -> None:
    """Adds timestep.step_warning to the scene's warnings (once)."""
    warning = step_warning(scene, model)
    if warning is not None and warning not in scene.warnings:
        scene.warnings.append(warning)


def simulate(scene: Scene, time: float | None = None, steps: int | None = None,
             record_every: float | None = None, record_state: bool = False, dt: float | None = None,
             retry_fractions: tuple[float, ...] = (), sim: Simulation | None = None) -> SimResult:
    """Builds and runs a scene. With `retry_fractions`, a diverged run is retried with dt scaled by
    each fraction in turn, and the result lists the fractions tried in `retries`. `sim`: the scene
    already built (Simulation(scene, dt=dt), not yet stepped), e.g. to report its warnings first."""
    sim = sim if sim is not None else Simulation(scene, dt=dt)
    res = sim.run(time=time, steps=steps, record_every=record_every, record_state=record_state)
    tried = []
    for frac in retry_fractions:
        if res.ok:
            break
        tried.append(frac)
        sim = Simulation(scene, dt=sim.model.dt * frac if dt is None else dt * frac)
        res = sim.run(time=time, steps=steps, record_every=record_every, record_state=record_state)
    res.retries = tried
    return res
