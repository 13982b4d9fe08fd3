"""Provides the palette reader: VXA materials (MatModel, failure, stress-strain data) to Materials."""

from __future__ import annotations

from typing import Any

import numpy as np

from engine.errors import SceneError
from engine.materials import Material
from engine.numtext import parse_number
from engine.vxa.dialects import read_damping
from engine.vxa.document import Node, ReadContext

MATERIAL_MODELS = {0: "linear", 1: "linear_failure", 2: "bilinear", 3: "data"}


def read_palette(ctx: ReadContext, vxc: Node, sim: Node, has_sim: bool) -> list[Material]:
    """Reads the palette in order (material index = position; the ID attribute is ignored)."""
    zeta_int, zeta_col, zeta_glob = read_damping(ctx, sim, has_sim)
    volume = sim.sub("Features").flag("VolumeEffectsEnabled", False)
    # voxevo's own exports of a scene with nu but no volume effects: nu stays in the beams' shear
    # modulus, as in the scene (other tools read such a file with nu = 0)
    keep_nu = volume or sim.sub("Features").flag("VoxevoPoissonInShear", False)
    materials, nus = [], []
    for node in vxc.sub("Palette").children("Material"):
        fields = _read_material(ctx, node)
        nus.append(fields["poissons_ratio"])
        if not keep_nu:
            fields["poissons_ratio"] = 0.0
        materials.append(Material(zeta_internal=zeta_int, zeta_collision=zeta_col, zeta_global=zeta_glob,
                                  **fields))
    ctx.info.poissons_ratio = tuple(nus)
    if not keep_nu and any(nu != 0 for nu in nus):
        ctx.warn(f"{sim.path}/Features/VolumeEffectsEnabled: off, so Poissons_Ratio "
                 f"{sorted(set(nus))} is read as 0 (VoxCAD and voxcraft-sim ignore it without "
                 "volume effects)")
    elif volume:
        ctx.warn(f"{sim.path}/Features/VolumeEffectsEnabled: 1; voxevo simulates Poisson effects as "
                 "Voxelyze 0.9 does (physics.md 11.3), which VoxCAD/voxcraft-sim do not match exactly")
    return materials


def _read_material(ctx: ReadContext, node: Node) -> dict:
    name = node.text("Name", "Default")
    where = f"{node.path} '{name}'"
    mech = node.sub("Mechanical")
    mat_type = node.int("MatType", 0)
    if mat_type != 0:
        ctx.warn(f"{node.path}/MatType ('{name}'): {mat_type} (internal, file or dither material) "
                 "is read as a single material")
    fields: dict[str, Any] = {
        "name": name,
        "youngs_modulus": mech.num("Elastic_Mod", 0.0),
        "density": mech.num("Density", 0.0),
        "poissons_ratio": mech.num("Poissons_Ratio", 0.0),
        "cte": mech.num("CTE", 0.0),
        "temp_phase": mech.num("MaterialTempPhase", 0.0),
        "mu_static": mech.num("uStatic", 0.0),
        "mu_kinetic": mech.num("uDynamic", 0.0),
        "color": _read_color(node.sub("Display")),
    }
    for key, tag in (("youngs_modulus", "Elastic_Mod"), ("density", "Density")):
        if not fields[key] > 0:
            raise SceneError(f"{where}: {tag} = {fields[key]!r} must be > 0")
    fields.update(_read_model(ctx, mech, where, fields["youngs_modulus"]))
    return fields


def _read_color(display: Node) -> tuple[float, float, float, float]:
    defaults = (("Red", 0.5), ("Green", 0.5), ("Blue", 0.5), ("Alpha", 1.0))
    red, green, blue, alpha = (display.num(tag, d) for tag, d in defaults)
    return red, green, blue, alpha


def _read_model(ctx: ReadContext, mech: Node, where: str, modulus: float) -> dict:
    """Maps MatModel (0 linear, 1 + failure, 2 bilinear, 3 data curve) onto Material fields."""
    code = mech.int("MatModel", 0)
    if code not in MATERIAL_MODELS:
        raise SceneError(f"{mech.path}/MatModel: {code} is not one of 0, 1, 2, 3")
    out: dict = {"model": MATERIAL_MODELS[code]}
    if code == 0:
        return out
    if code == 2:
        out["plastic_modulus"] = mech.num("Plastic_Mod", 0.0)
        out["yield_stress"] = mech.num("Yield_Stress", 0.0)
    if code == 3:
        # VoxCAD (ValidateSSData) and Voxelyze (setModel): E is the curve's first slope and the
        # material fails at the curve's last point, whatever Elastic_Mod and Fail_* say
        out["strain_data"], out["stress_data"] = _read_ss_data(mech)
        curve = zip(out["strain_data"], out["stress_data"], strict=True)
        pts = [(e, s) for e, s in curve if (e, s) != (0.0, 0.0)]
        if pts and pts[0][0] > 0:
            slope = pts[0][1] / pts[0][0]
            if abs(slope - modulus) > 1e-6 * abs(slope):
                ctx.warn(f"{mech.path}/Elastic_Mod ({where.split(' ', 1)[1]}): {modulus!r} differs from "
                         f"the data curve's first slope {slope:.9g}; the slope is used, as VoxCAD and "
                         "Voxelyze do")
            out["youngs_modulus"] = slope
            out["fail_stress"] = pts[-1][1]
        return out
    by_strain = mech.int("FailModel", 0) == 1
    fail = mech.num("Fail_Strain", 0.0) if by_strain else mech.num("Fail_Stress", 0.0)
    if fail > 0:
        out["fail_stress"] = _stress_at(out, modulus, fail) if by_strain else fail
    elif code == 1:
        ctx.warn(f"{mech.path}/MatModel ({where.split(' ', 1)[1]}): 1 (linear with failure) without a "
                 "positive Fail_Stress or Fail_Strain; read as linear without failure (voxcraft-sim "
                 "rejects the failure)")
        out["model"] = "linear"
    return out


def _stress_at(model: dict, modulus: float, strain: float) -> float:
    """Stress at a failure strain, for FailModel 1 (the thresholds are stored as stress)."""
    if model["model"] == "bilinear" and modulus > 0 and strain > model["yield_stress"] / modulus:
        eps_y = model["yield_stress"] / modulus
        return model["yield_stress"] + model["plastic_modulus"] * (strain - eps_y)
    if model["model"] == "data" and model["strain_data"]:
        return float(np.interp(strain, model["strain_data"], model["stress_data"]))
    return modulus * strain


def _read_ss_data(mech: Node) -> tuple[tuple[float, ...], tuple[float, ...]]:
    ss = mech.sub("SSData")
    n = ss.int("NumDataPts", 0)
    series = []
    for group, prefix in (("StrainData", "Strain"), ("StressData", "Stress")):
        node = ss.sub(group)
        values = tuple(parse_number(el.text, f"{node.path}/{el.tag}")
                       for el in node.el if el.tag.startswith(prefix))
        if len(values) != n:
            raise SceneError(f"{node.path}: {len(values)} values, NumDataPts says {n}")
        series.append(values)
    return series[0], series[1]
