"""Provides write_vxa and scene_to_vxa: a Scene as a VXA 1.0 file that VoxCAD and evosoro open."""

from __future__ import annotations

import base64
import dataclasses
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from engine.errors import SceneError
from engine.materials import Material
from engine.mathtree import MathTree
from engine.scene import Actuation, BoundaryCondition, Box, FractionBox, Scene
from engine.vxa.palette import MATERIAL_MODELS


class _XmlOut:
    """Collects indented XML lines."""

    def __init__(self) -> None:
        self.lines: list[str] = []
        self.depth = 0

    def open(self, tag: str, **attrs: str) -> None:
        attr = "".join(f" {k}={quoteattr(v)}" for k, v in attrs.items())
        self.lines.append(f"{'  ' * self.depth}<{tag}{attr}>")
        self.depth += 1

    def close(self, tag: str) -> None:
        self.depth -= 1
        self.lines.append(f"{'  ' * self.depth}</{tag}>")

    def leaf(self, tag: str, value) -> None:
        self.lines.append(f"{'  ' * self.depth}<{tag}>{_fmt(value)}</{tag}>")

    def cdata(self, tag: str, text: str) -> None:
        self.lines.append(f"{'  ' * self.depth}<{tag}><![CDATA[{text}]]></{tag}>")

    def leaves(self, tag: str, items: dict) -> None:
        self.open(tag)
        for k, v in items.items():
            self.leaf(k, v)
        self.close(tag)

    def comment(self, text: str) -> None:
        self.lines.append(f"{'  ' * self.depth}<!-- {text.replace('--', '- -')} -->")


def _fmt(value) -> str:
    """Formats a value locale-independently: floats as repr (always a '.'), bools as 0/1."""
    if isinstance(value, (bool, np.bool_)):
        return "1" if value else "0"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value) + 0.0)
    return escape(str(value))


def write_vxa(scene: Scene, path, strict: bool = False) -> None:
    """Writes a scene as a VXA 1.0 file that VoxCAD and evosoro open; see scene_to_vxa."""
    Path(path).write_text(scene_to_vxa(scene, strict=strict), encoding="utf-8")


def scene_to_vxa(scene: Scene, strict: bool = False) -> str:
    """Returns a scene as VXA 1.0 text (Simulator, Environment, VXC 0.94).

    Args:
        scene: the scene; it is validated first.
        strict: raise when the scene holds something VXA cannot say (materials with different
            damping, an actuation with both a base and an amplitude, a stop formula that is not a
            MathTree). By default those are approximated and listed in XML comments at the top.

    Raises:
        SceneError: the scene is invalid, or (strict) not representable.
    """
    scene = _on_absolute_clock(scene.validate())
    out = _XmlOut()
    out.lines.append('<?xml version="1.0" encoding="UTF-8"?>')
    out.comment("written by voxevo")
    out.open("VXA", Version="1.0")
    lost: list[str] = []
    _write_simulator(out, scene, lost)
    _write_environment(out, scene, lost)
    _write_vxc(out, scene)
    out.close("VXA")
    if lost and strict:
        raise SceneError(f"scene '{scene.name}': cannot be written to VXA exactly: {'; '.join(lost)}")
    for line in lost:
        out.lines.insert(2, f"<!-- voxevo: {line.replace('--', '- -')} -->")
    return "\n".join(out.lines) + "\n"


def _on_absolute_clock(scene: Scene) -> Scene:
    """The scene with its actuation on VoxCAD's absolute clock, which is what a VXA file means.

    A from-start clock (sine at phase 0 at switch-on) is the absolute one with every voxel's phase
    moved back by start_time / period: sin(2 pi ((t - S) / P + phase)) = sin(2 pi (t / P + phase - S / P)).
    Only the fractional part of S / P is subtracted (whole periods change nothing), into the
    per-voxel PhaseOffset that evosoro reads; T is 0 before InitCmTime on both clocks.
    """
    act = scene.actuation
    if act is None or act.clock == "absolute":
        return scene
    absolute = dataclasses.replace(act, clock="absolute")
    periods = act.start_time / act.period
    shift = periods - np.floor(periods)
    if act.amplitude == 0 or shift == 0:  # a static temperature, or whole periods: nothing to move
        return dataclasses.replace(scene, actuation=absolute)
    grid = np.asarray(scene.grid)
    phase = np.zeros(grid.shape) if scene.phase_offset is None else np.asarray(scene.phase_offset, float)
    return dataclasses.replace(scene, actuation=absolute, phase_offset=phase - shift)


def _time_step_fields(scene: Scene) -> dict:
    """Integration: DtFrac is a fraction of VoxCAD's recommended step (voxevo's reference rule).

    A scene on voxevo's safe rule gets the DtFrac that gives its own step in VoxCAD, plus
    VoxevoDtRule/VoxevoDtFrac, which voxevo reads back so that its step is exactly the scene's.
    """
    fields: dict[str, object] = {"Integrator": 0, "DtFrac": float(scene.dt_frac)}
    if scene.dt_rule == "reference":
        return fields
    # the step as build_model sets it, from the same NumPy helpers (no Numba: the service exports too)
    from engine.builder import _link_materials, _voxels_and_links, stiffness_materials, voxel_material_table
    from engine.timestep import reference_time_step, safe_time_step

    grid = np.asarray(scene.grid)
    index, _, voxel_links, link_ends = _voxels_and_links(grid)
    voxel_mat = grid[index[:, 0], index[:, 1], index[:, 2]].astype(np.int64) - 1
    materials, voxel_mat = stiffness_materials(scene, index, voxel_mat)
    link_mat, mat_link = _link_materials(scene, materials, voxel_mat, link_ends)
    mat_voxel = voxel_material_table(materials, scene.voxel_size, scene.gravity,
                                     rotation_damping=scene.rotation_damping)
    dt_ref = reference_time_step(mat_voxel, mat_link, voxel_mat, link_ends, link_mat)
    dt_safe = safe_time_step(mat_voxel, mat_link, voxel_mat, voxel_links, link_ends, link_mat, scene)
    dt = dt_safe * scene.dt_frac
    fields["DtFrac"] = float(dt / dt_ref)
    fields.update({"VoxevoDtRule": scene.dt_rule, "VoxevoDtFrac": float(scene.dt_frac)})
    return fields


def _write_simulator(out: _XmlOut, scene: Scene, lost: list[str]) -> None:
    out.open("Simulator")
    out.leaves("Integration", _time_step_fields(scene))
    first = scene.materials[0]
    damping = (first.zeta_internal, first.zeta_collision, first.zeta_global)
    if any((m.zeta_internal, m.zeta_collision, m.zeta_global) != damping for m in scene.materials):
        lost.append("materials differ in damping; VXA has one value, material 1's is written")
    out.leaves("Damping", dict(zip(("BondDampingZ", "ColDampingZ", "SlowDampingZ"),
                                   map(float, damping), strict=True)))
    out.leaves("Collisions", {"SelfColEnabled": scene.collisions, "ColSystem": 3, "CollisionHorizon": 2.0})
    volume = bool(scene.volume_effects)  # without it the tools (and our reader) keep nu out of the stress
    features: dict[str, object] = {"VolumeEffectsEnabled": volume, "MaxVelLimitEnabled": 0, "BlendingEnabled": 0}
    if not volume and any(m.poissons_ratio != 0 for m in scene.materials):
        features["VoxevoPoissonInShear"] = 1  # read back with nu (shear modulus) and no volume effects
    # the voxel model's rules where they are not Voxelyze 0.9's (read back by dialects.read_cvxs_rules;
    # voxevo writes no Simulator/GA, so its files read as Voxelyze 0.9 otherwise)
    if scene.rotation_damping != 1.0:
        features["VoxevoRotationDamping"] = float(scene.rotation_damping)
    if scene.friction != "voxelyze":
        features["VoxevoFriction"] = scene.friction
    if scene.collision_model != "voxelyze":
        features["VoxevoCollisionModel"] = scene.collision_model
    if scene.bond_strain != "voxelyze":
        features["VoxevoBondStrain"] = scene.bond_strain
    if scene.bond_mode != "voxelyze":
        features["VoxevoBondMode"] = scene.bond_mode
    out.leaves("Features", features)
    _write_stop(out, scene, lost)
    if scene.actuation is not None:
        out.leaf("EnableExpansion", not scene.actuation.contraction_only)
    out.close("Simulator")


def _write_stop(out: _XmlOut, scene: Scene, lost: list[str]) -> None:
    out.open("StopCondition")
    if scene.stop_time is not None:
        out.leaf("StopConditionType", 2)
        out.leaf("StopConditionValue", float(scene.stop_time))
    elif scene.stop_steps is not None:
        out.leaf("StopConditionType", 1)
        out.leaf("StopConditionValue", int(scene.stop_steps))
    else:
        out.leaf("StopConditionType", 0)
    if scene.actuation is not None and scene.actuation.start_time:
        out.leaf("InitCmTime", float(scene.actuation.start_time))
    if isinstance(scene.stop_formula, MathTree):
        out.open("StopConditionFormula")
        out.lines.append(scene.stop_formula.to_xml("  " * out.depth))
        out.close("StopConditionFormula")
    elif scene.stop_formula is not None:
        lost.append("stop_formula is a Python callable, not a MathTree; not written")
    out.close("StopCondition")
    if scene.stop_time is not None and scene.stop_steps is not None:
        # VXA has one stop condition; the step limit goes into the legacy SimStop element.
        out.leaves("SimStop", {"SimStopTime": float(scene.stop_time), "SimStopStep": int(scene.stop_steps)})


def _write_environment(out: _XmlOut, scene: Scene, lost: list[str]) -> None:
    out.open("Environment")
    regions = [r for bc in scene.boundary_conditions for r in _bc_regions(bc, np.asarray(scene.grid))]
    out.open("Boundary_Conditions")
    out.leaf("NumBCs", len(regions))
    for region in regions:
        out.leaves("FRegion", region)
    out.close("Boundary_Conditions")
    g = float(scene.gravity)
    out.leaves("Gravity", {"GravEnabled": g != 0, "GravAcc": -g, "FloorEnabled": scene.floor})
    out.leaves("Thermal", _thermal_fields(scene.actuation, lost))
    if scene.actuation is not None and scene.actuation.max_length_factor is not None:
        # evosoro's size cap (1 + GrowthAmplitude); read back as the same cap
        out.leaf("GrowthAmplitude", float(scene.actuation.max_length_factor) - 1.0)
    if scene.drag != 0.0:
        # evosoro _voxcad_land_water's fluid, which also switches gravity and the floor off
        out.leaf("FluidEnvironment", 1)
        out.leaf("AggregateDragCoefficient", float(scene.drag))
        if scene.gravity != 0.0 or scene.floor:
            lost.append("gravity or the floor together with drag (FluidEnvironment turns both off)")
    out.close("Environment")


def _thermal_fields(act: Actuation | None, lost: list[str]) -> dict:
    """TempBase is written as 0, so the absolute legacy TempAmp equals TempAmplitude."""
    if act is None:
        return {"TempEnabled": 0, "TempAmplitude": 0.0, "TempAmp": 0.0, "TempBase": 0.0,
                "VaryTempEnabled": 0, "TempPeriod": 0.1}
    vary = act.amplitude != 0 or act.base == 0
    if vary and act.base != 0:
        lost.append(f"actuation base {act.base!r} with amplitude {act.amplitude!r} (VXA has no offset)")
    amplitude = float(act.amplitude if vary else act.base)
    return {"TempEnabled": 1, "TempAmplitude": amplitude, "TempAmp": amplitude, "TempBase": 0.0,
            "VaryTempEnabled": vary, "TempPeriod": float(act.period)}


def _bc_regions(bc: BoundaryCondition, grid) -> list[dict]:
    """The FRegions of one condition: one box per Box/FractionBox, else one per voxel.

    `grid` is the structure (or just its shape: then every cell counts as a voxel). Under the
    tools' touching rule (see FractionBox) a box drawn on voxel faces is ambiguous to rounding, so
    lattice boxes are written a quarter pitch inside their voxels' faces: they select the same
    voxels by touching and by centre. VXA splits a region's load among the voxels it selects, so
    loads are scaled so that each voxel gets what the scene says.
    """
    if isinstance(grid, np.ndarray):
        shape, occupied = grid.shape, grid > 0
    else:
        shape = tuple(int(n) for n in grid)
        occupied = np.ones(shape, dtype=bool)
    selected = bc.mask(shape) & occupied
    n_selected = int(selected.sum())

    def lattice_box(lo, hi) -> tuple:
        return (tuple((a + 0.25) / n for a, n in zip(lo, shape, strict=True))
                + tuple((b - a - 0.5) / n for a, b, n in zip(lo, hi, shape, strict=True)))

    if isinstance(bc.where, FractionBox):
        boxes = [tuple(getattr(bc.where, a) for a in ("x", "y", "z", "dx", "dy", "dz"))]
        scale = 1.0 if bc.split else float(n_selected)
    elif isinstance(bc.where, Box):
        lo = [min(max(v, 0), n) for v, n in zip(bc.where.lo, shape, strict=True)]
        hi = [min(max(v, 0), n) for v, n in zip(bc.where.hi, shape, strict=True)]
        boxes = [lattice_box(lo, hi)] if all(b > a for a, b in zip(lo, hi, strict=True)) else []
        scale = 1.0 if bc.split else float(n_selected)
    else:
        boxes = [lattice_box(ijk, [v + 1 for v in ijk]) for ijk in np.argwhere(selected).tolist()]
        scale = 1.0 / n_selected if bc.split and n_selected else 1.0
    out = []
    for x, y, z, dx, dy, dz in boxes:
        region = {"PrimType": 0, "X": x, "Y": y, "Z": z, "dX": dx, "dY": dy, "dZ": dz, "Radius": 0.0,
                  "DofFixed": int(bc.fixed)}
        for prefix, vec, k in (("Force", bc.force, scale), ("Torque", bc.torque, scale),
                               ("Displace", bc.displacement, 1.0), ("AngDisplace", bc.rotation, 1.0)):
            region.update({f"{prefix}{a}": float(v) * k for a, v in zip("XYZ", vec, strict=True)})
        out.append(region)
    return out


def _write_vxc(out: _XmlOut, scene: Scene) -> None:
    out.open("VXC", Version="0.94")
    lattice = {"Lattice_Dim": float(scene.voxel_size)}
    lattice.update({f"{a}_Dim_Adj": 1.0 for a in "XYZ"})
    lattice.update({k: 0.0 for k in ("X_Line_Offset", "Y_Line_Offset", "X_Layer_Offset", "Y_Layer_Offset")})
    out.leaves("Lattice", lattice)
    out.leaves("Voxel", {"Vox_Name": "BOX", "X_Squeeze": 1.0, "Y_Squeeze": 1.0, "Z_Squeeze": 1.0})
    out.open("Palette")
    for m in scene.materials:
        _write_material(out, m)
    out.close("Palette")
    _write_structure(out, scene)
    out.close("VXC")


def _write_material(out: _XmlOut, m: Material) -> None:
    out.open("Material")
    out.leaf("MatType", 0)
    out.leaf("Name", m.name)
    out.leaves("Display", dict(zip(("Red", "Green", "Blue", "Alpha"), map(float, m.color), strict=True)))
    out.open("Mechanical")
    code = {v: k for k, v in MATERIAL_MODELS.items()}[m.model]
    if code == 0 and m.fail_stress is not None:
        code = 1  # VoxCAD ignores Fail_Stress under MatModel 0
    mech = {"MatModel": code, "Elastic_Mod": float(m.youngs_modulus),
            "Plastic_Mod": float(m.plastic_modulus or 0.0), "Yield_Stress": float(m.yield_stress or 0.0),
            "FailModel": 0, "Fail_Stress": float(m.fail_stress or 0.0), "Density": float(m.density),
            "Poissons_Ratio": float(m.poissons_ratio), "CTE": float(m.cte),
            "MaterialTempPhase": float(m.temp_phase), "uStatic": float(m.mu_static),
            "uDynamic": float(m.mu_kinetic)}
    for k, v in mech.items():
        out.leaf(k, v)
    if m.model == "data":
        # VoxCAD wants the curve from (0, 0); it fails the material at the last point
        strains, stresses = tuple(m.strain_data), tuple(m.stress_data)
        if not (strains and strains[0] == 0 and stresses[0] == 0):
            strains, stresses = (0.0, *strains), (0.0, *stresses)
        out.open("SSData")
        out.leaf("NumDataPts", len(strains))
        curves = (("StrainData", "Strain", strains), ("StressData", "Stress", stresses))
        for group, prefix, values in curves:
            out.leaves(group, {f"{prefix}{i}": float(v) for i, v in enumerate(values, 1)})
        out.close("SSData")
    out.close("Mechanical")
    out.close("Material")


def _write_structure(out: _XmlOut, scene: Scene) -> None:
    grid = np.asarray(scene.grid)
    if int(grid.max()) > 255:
        raise SceneError(f"scene '{scene.name}': VXA stores material indices in a byte; "
                         f"{int(grid.max())} > 255")
    ascii_ok = int(grid.max()) <= 9
    out.open("Structure", Compression="ASCII_READABLE" if ascii_ok else "BASE64")
    x, y, z = grid.shape
    out.leaf("X_Voxels", x)
    out.leaf("Y_Voxels", y)
    out.leaf("Z_Voxels", z)
    out.open("Data")
    for k in range(z):
        layer = grid[:, :, k].T.ravel().astype(np.uint8)  # x fastest, then y
        if ascii_ok:
            text = (layer + ord("0")).tobytes().decode("ascii")
        else:
            text = base64.b64encode(layer.tobytes()).decode("ascii")
        out.cdata("Layer", text)
    out.close("Data")
    if scene.phase_offset is not None:
        phase = np.asarray(scene.phase_offset, dtype=float)
        out.open("PhaseOffset")
        for k in range(z):
            out.cdata("Layer", ", ".join(repr(float(v)) for v in phase[:, :, k].T.ravel()))
        out.close("PhaseOffset")
    if scene.voxel_stiffness is not None:  # evosoro's per-voxel modulus, one value per cell (0: no voxel)
        stiff = np.where(grid > 0, np.asarray(scene.voxel_stiffness, dtype=float), 0.0)
        out.open("Stiffness")
        for k in range(z):
            out.cdata("Layer", ", ".join(repr(float(v)) for v in stiff[:, :, k].T.ravel()))
        out.close("Stiffness")
    out.close("Structure")
