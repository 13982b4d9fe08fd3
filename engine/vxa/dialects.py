"""Provides the simulator and environment settings whose meaning differs between VoxCAD, evosoro and
voxcraft-sim: damping, gravity, collisions, thermal actuation, stop conditions."""

from __future__ import annotations

import xml.etree.ElementTree as ET

from engine.errors import SceneError
from engine.mathtree import MathTree, first_stop_time, parse_math_tree
from engine.numtext import parse_number
from engine.scene import Actuation
from engine.vxa.document import Node, ReadContext

VOXCRAFT_STEP_CAP = 1_000_000  # voxcraft-sim stops every simulation after this many steps
DEFAULT_DAMPING = (0.1, 1.0, 1.0)  # BondDampingZ, ColDampingZ, SlowDampingZ when an entry is missing
STOP_VARIABLES = frozenset({"t", "x", "y", "z"})


def read_damping(ctx: ReadContext, sim: Node, has_sim: bool) -> tuple[float, float, float]:
    """Returns (BondDampingZ, ColDampingZ, SlowDampingZ), with each tool's values for a missing element."""
    damping = sim.child("Damping")
    if damping is None:
        if ctx.dialect == "1.1" and has_sim:
            ctx.warn(f"{sim.path}/Damping: absent; voxcraft-sim leaves damping uninitialised, "
                     f"voxevo uses BondDampingZ/ColDampingZ/SlowDampingZ = {DEFAULT_DAMPING}")
            return DEFAULT_DAMPING
        # no Damping element: evosoro's simulator keeps its CVX_Sim constructor's values, SlowDampingZ
        # 0.001 (its reader's 1.0 is for an entry missing inside the element); its voxelyzeMain runs a file
        # without the element bit for bit as with BondDampingZ 0.1, ColDampingZ 1, SlowDampingZ 0.001
        return DEFAULT_DAMPING[0], DEFAULT_DAMPING[1], 0.001
    values = []
    for tag, default in zip(("BondDampingZ", "ColDampingZ", "SlowDampingZ"), DEFAULT_DAMPING, strict=True):
        v = damping.num(tag, default)
        if v < 0:
            raise SceneError(f"{damping.path}/{tag}: {v!r} must be >= 0")
        values.append(v)
    return values[0], values[1], values[2]


def read_gravity(ctx: ReadContext, env: Node | None) -> tuple[float, bool]:
    """Returns (gravity m/s^2 along -z, floor). voxcraft ignores GravEnabled and defaults on."""
    grav = None if env is None else env.child("Gravity")
    if ctx.dialect == "1.1":
        if grav is None:
            return 9.81, True
        return -grav.num("GravAcc", -9.81), grav.flag("FloorEnabled", True)
    if grav is None:
        return 0.0, False
    g = -grav.num("GravAcc", -9.81) if grav.flag("GravEnabled", False) else 0.0
    return g + 0.0, grav.flag("FloorEnabled", False)


def read_collisions(ctx: ReadContext, sim: Node) -> bool:
    col = sim.sub("Collisions")
    ctx.info.col_system = col.int("ColSystem", 3) if col.has("ColSystem") else None
    ctx.info.collision_horizon = col.num("CollisionHorizon", 2.0) if col.has("CollisionHorizon") else None
    if ctx.info.col_system is not None and ctx.info.col_system not in (0, 1, 2, 3):
        ctx.warn(f"{col.path}/ColSystem: {ctx.info.col_system} is not a known collision system; "
                 "voxevo uses its surface-pair scheme")
    if ctx.dialect == "1.1":
        return sim.sub("AttachDetach").flag("EnableCollision", True)
    return col.flag("SelfColEnabled", False)


def read_thermal(ctx: ReadContext, env: Node | None, sim: Node) -> tuple[Actuation | None, float]:
    """Maps Thermal onto Actuation; returns it with TempPeriod (for stop type 3)."""
    th = (env or Node(ET.Element("Environment"), "VXA/Environment")).sub("Thermal")
    base = th.num("TempBase", 25.0)
    if th.has("TempAmplitude"):
        amplitude = th.num("TempAmplitude", 0.0)
    else:  # legacy TempAmp is absolute: the amplitude is measured from TempBase
        amplitude = th.num("TempAmp", base) - base
    period = th.num("TempPeriod", 0.1)
    ctx.info.temp_base = base
    if not th.flag("TempEnabled", False):
        return None, period
    if not period > 0:
        raise SceneError(f"{th.path}/TempPeriod: {period!r} must be > 0")
    if ctx.dialect == "1.1":
        contraction_only = not sim.flag("EnableExpansion", False)
    else:
        contraction_only = sim.has("EnableExpansion") and not sim.flag("EnableExpansion", True)
    # VoxCAD's clock: T = A sin(2 pi (t / TempPeriod + phase)) in absolute time t, switched on at
    # evosoro's InitCmTime (mid-cycle if it falls there) and 0 (nominal size) before it, as
    # evosoro's CVXS_Voxel scales a voxel only once CurTime >= InitCmTime
    start = sim.sub("StopCondition").num("InitCmTime", 0.0)
    cap = _evosoro_size_cap(ctx, env, sim)
    if th.flag("VaryTempEnabled", False):
        act = Actuation(amplitude=amplitude, period=period, start_time=start,
                        contraction_only=contraction_only, clock="absolute", max_length_factor=cap)
    else:  # a static temperature: the voxels take the amplitude as a constant relative temperature
        act = Actuation(amplitude=0.0, period=period, base=amplitude, start_time=start,
                        contraction_only=contraction_only, clock="absolute", max_length_factor=cap)
    return act, period


def _is_evosoro(sim: Node) -> bool:
    """Simulator/GA (the fitness-file settings of evosoro's CVX_SimGA) marks a file evosoro wrote or
    reads; VoxCAD and voxcraft-sim neither write nor read it."""
    return sim.has("GA")


def _evosoro_size_cap(ctx: ReadContext, env: Node | None, sim: Node) -> float | None:
    """evosoro's cap on a voxel's size, 1 + Environment/GrowthAmplitude (CVXS_Voxel::EulerStep holds
    the scale at its last value once it would rise past (1 + GrowthAmplitude) x nominal; the element
    reads as 0 when absent, so an evosoro file's voxels only shrink). For evosoro files (Simulator/GA)
    and files that give GrowthAmplitude (only evosoro reads it; voxevo's writer puts it there for a
    capped scene); None (no cap, as in VoxCAD and voxcraft-sim) otherwise."""
    if ctx.dialect == "1.1":
        return None
    if env is None or not env.has("GrowthAmplitude"):
        return 1.0 if _is_evosoro(sim) else None  # evosoro reads an absent GrowthAmplitude as 0
    growth = env.num("GrowthAmplitude", 0.0)
    if not 1.0 + growth > 0:
        raise SceneError(f"{env.path}/GrowthAmplitude: {growth!r} caps the voxel size at "
                         f"{1.0 + growth:g} x nominal; it must be > -1")
    return 1.0 + growth


def read_stop(ctx: ReadContext, sim: Node, period: float) -> tuple[float | None, int | None, MathTree | None]:
    """Returns (stop_time, stop_steps, stop_formula) from StopCondition (and legacy SimStop)."""
    sc = sim.sub("StopCondition")
    formula = _read_stop_formula(sc)
    formula_time = first_stop_time(formula) if formula and formula.variables() <= {"t"} else None
    if ctx.dialect == "1.1":
        if sc.has("StopConditionType"):
            ctx.warn(f"{sc.path}/StopConditionType: voxcraft-sim stops on StopConditionFormula only; ignored")
        return formula_time, VOXCRAFT_STEP_CAP, formula
    kind, value = sc.int("StopConditionType", 0), sc.num("StopConditionValue", 0.0)
    stop_time = stop_steps = None
    if kind == 1:
        stop_steps = int(value)
        if _is_evosoro(sim):
            # evosoro's loop tests CVX_Sim::StopConditionMet before each step and that stops once
            # CurStepCount > (int)(StopConditionValue + 0.5): N + 1 steps (and not before
            # CurTime > InitCmTime, so at least one step)
            stop_steps = max(int(value + 0.5) + 1, 1)
            start = sc.num("InitCmTime", 0.0)
            if start > 0:
                ctx.warn(f"{sc.path}/StopConditionType: 1 (steps) with InitCmTime {start:g} s: should "
                         f"{stop_steps} steps end before it, evosoro keeps stepping until t > InitCmTime; "
                         f"voxevo stops after {stop_steps}")
    elif kind == 2:
        stop_time = value
    elif kind == 3:
        stop_time = value * period
    elif kind in (4, 5, 6):
        ctx.warn(f"{sc.path}/StopConditionType: {kind} (energy/motion based) is not modelled; "
                 "using a time limit if the file gives one")
    elif kind != 0:
        raise SceneError(f"{sc.path}/StopConditionType: {kind} is not one of 0-6")
    legacy = sim.sub("SimStop")
    if stop_time is None:
        stop_time = formula_time if formula_time is not None else (
            legacy.num("SimStopTime", 0.0) if legacy.has("SimStopTime") else None)
    if stop_steps is None and legacy.has("SimStopStep"):
        stop_steps = legacy.int("SimStopStep", 0)
    return stop_time, stop_steps, formula


def _read_stop_formula(sc: Node) -> MathTree | None:
    node = sc.child("StopConditionFormula")
    if node is None:
        return None
    tree = parse_math_tree(node.el, node.path, parse_number)
    extra = tree.variables() - STOP_VARIABLES
    if extra:
        raise SceneError(f"{node.path}: uses {sorted(extra)}; a stop formula may use only t, x, y, z")
    return tree
