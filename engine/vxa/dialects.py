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


def read_fluid(ctx: ReadContext, env: Node | None, gravity: float, floor: bool) -> tuple[float, float, bool]:
    """Returns (drag kg/m^3, gravity, floor): evosoro _voxcad_land_water's FluidEnvironment = 1 turns
    gravity and the floor off (CVXS_Voxel::CalcTotalForce, ::CalcFloorEffect: neutral buoyancy) and
    adds drag on the surface, AggregateDragCoefficient (0 when absent, as that engine reads it)."""
    if env is None or ctx.dialect == "1.1" or not env.flag("FluidEnvironment", False):
        return 0.0, gravity, floor
    if not env.has("AggregateDragCoefficient"):
        ctx.warn(f"{env.path}/AggregateDragCoefficient: absent with FluidEnvironment 1; evosoro's "
                 "_voxcad_land_water reads it as 0, so the body floats without gravity, floor or drag")
    drag = env.num("AggregateDragCoefficient", 0.0)
    if not drag >= 0:
        raise SceneError(f"{env.path}/AggregateDragCoefficient: {drag!r} must be >= 0 (a drag "
                         "coefficient, kg/m^3)")
    if ctx.info.evosoro_engine != "land_water":
        ctx.warn(f"{env.path}/FluidEnvironment: 1 is read by evosoro's _voxcad_land_water engine only; "
                 "simulated as that engine does (drag, no gravity or floor)")
    return drag, 0.0, False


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


# Elements only evosoro's second bundled engine, _voxcad_land_water, reads (CVX_Environment::ReadXML);
# its Python side writes both into every file it makes for that engine, fluid or not.
LAND_WATER_ELEMENTS = ("FluidEnvironment", "AggregateDragCoefficient")


def evosoro_engine(ctx: ReadContext, env: Node | None, sim: Node) -> str | None:
    """Which of evosoro's two bundled engines a VXA 1.0 file is for, from what the file holds.

    "voxcad" (evosoro/_voxcad, the default engine): Simulator/GA, or Environment/GrowthAmplitude,
    which only that engine reads. "land_water" (evosoro/_voxcad_land_water): Simulator/GA with
    FluidEnvironment or AggregateDragCoefficient, which only that engine reads, and no
    GrowthAmplitude. None: not an evosoro file (VoxCAD's, voxcraft's).
    """
    if ctx.dialect == "1.1" or env is None:
        return "voxcad" if ctx.dialect != "1.1" and _is_evosoro(sim) else None
    growth = env.has("GrowthAmplitude")
    marks = [tag for tag in LAND_WATER_ELEMENTS if env.has(tag)]
    if marks and growth:
        ctx.warn(f"{env.path}: holds GrowthAmplitude (read only by evosoro's _voxcad engine) and "
                 f"{'/'.join(marks)} (read only by its _voxcad_land_water engine); read as a _voxcad "
                 "file (the growth cap applies)")
    if growth:
        return "voxcad"
    if _is_evosoro(sim):
        return "land_water" if marks else "voxcad"
    return None


def read_cvxs_rules(ctx: ReadContext, sim: Node) -> dict:
    """The Scene fields of the voxel model: for evosoro files (either engine) the CVXS rules their
    bundled Voxelyze applies (docs/vxa-dialects.md: CVXS_Voxel::EulerStep's angular damping 10 x
    SlowDampingZ, CVXS_Voxel::CalcFloorEffect's friction, CVXS_BondCollision's contact,
    CVXS_BondInternal's strain over the nominal size and small-angle rule), Voxelyze
    0.9's otherwise; a file voxevo wrote says which in Simulator/Features/Voxevo* (writer.py)."""
    feats = sim.sub("Features")
    evosoro = ctx.info.evosoro_engine is not None
    rotation = feats.num("VoxevoRotationDamping", 10.0 if evosoro else 1.0)
    if not rotation >= 0:
        raise SceneError(f"{feats.path}/VoxevoRotationDamping: {rotation!r} must be >= 0")
    out: dict = {"rotation_damping": rotation}
    for field, tag in (("friction", "VoxevoFriction"), ("collision_model", "VoxevoCollisionModel"),
                       ("bond_strain", "VoxevoBondStrain"), ("bond_mode", "VoxevoBondMode")):
        out[field] = feats.text(tag, "cvxs" if evosoro else "voxelyze").strip()
        if out[field] not in ("voxelyze", "cvxs"):
            raise SceneError(f"{feats.path}/{tag}: {out[field]!r} must be 'voxelyze' or 'cvxs'")
    return out


def _evosoro_size_cap(ctx: ReadContext, env: Node | None, sim: Node) -> float | None:
    """evosoro's cap on a voxel's size, 1 + Environment/GrowthAmplitude (CVXS_Voxel::EulerStep in
    evosoro/_voxcad holds the scale at its last value once it would rise past (1 + GrowthAmplitude) x
    nominal; the element reads as 0 when absent, so such a file's voxels only shrink). Only for files
    of that engine (VxaInfo.evosoro_engine "voxcad", set by the reader from evosoro_engine); None (no
    cap) otherwise: VoxCAD, voxcraft-sim and evosoro's _voxcad_land_water engine have none (the last
    clamps the length factor from below only, at MIN_TEMP_FACTOR 0.1, which no sample file reaches)."""
    if ctx.info.evosoro_engine != "voxcad":
        return None
    if env is None or not env.has("GrowthAmplitude"):
        return 1.0  # evosoro reads an absent GrowthAmplitude as 0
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
