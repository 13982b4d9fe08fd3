"""Provides Material, the per-voxel material model (physics.md sections 1.3, 2, 12)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from engine.errors import SceneError

# Stress-strain models (section 12): "linear" (fails only if fail_stress is given), "linear_failure"
# (linear, fail_stress required), "bilinear" (E up to yield_stress, then plastic_modulus; plastic
# unloading), "data" (a piecewise-linear curve through (0, 0) given by strain_data / stress_data; E
# is its first slope; beyond the last point the last segment is extrapolated; it fails only if
# fail_stress is given).
MATERIAL_MODELS = ("linear", "linear_failure", "bilinear", "data")
FLT_EPSILON = 1.1920929e-07  # float32 machine epsilon (Voxelyze's FLT_EPSILON)


# What Material.validate accepts (lo, hi, unit). Physical with a wide margin: E from softer than any
# gel to ten times diamond, density from below air's to 1e6 times water's (evosoro scales it to 1e6),
# |CTE| up to 1/degC (actuators use about 0.01), friction and damping ratios up to 100. Inside these
# ranges, and for voxel sizes in engine.scene.VOXEL_SIZE_RANGE, every derived float32 constant of the
# material tables (mass, inertia, stiffness, damping, contact stiffness) stays a finite, normal number
# and the time-step rules give a positive step (tests/engine/test_bad_vxa.py builds the corners).
# Outside them the float32 tables underflow or overflow (density 1e-300 gives a zero mass, dt = 0).
MATERIAL_RANGES = {
    "youngs_modulus": (1e-2, 1e13, "Pa"),
    "density": (1e-3, 1e10, "kg/m^3"),
    "cte": (-1.0, 1.0, "1/degC"),
    "mu_static": (0.0, 100.0, ""),
    "mu_kinetic": (0.0, 100.0, ""),
    "zeta_internal": (0.0, 100.0, ""),
    "zeta_global": (0.0, 100.0, ""),
    "zeta_collision": (0.0, 100.0, ""),
}


@dataclass(frozen=True)
class Material:
    """One material of a palette. SI units.

    Defaults are Voxelyze's `CVX_Material::clear` except density and E, which follow `addMaterial`
    (1e3 kg/m^3, 1 MPa), the values every example in the field starts from.
    """

    name: str = "material"
    youngs_modulus: float = 1e6  # Pa
    poissons_ratio: float = 0.0
    density: float = 1e3  # kg/m^3
    cte: float = 0.0  # 1/degC, thermal expansion; its sign sets the actuation phase
    temp_phase: float = 0.0  # fraction of a period added to this material's actuation phase
    mu_static: float = 0.0
    mu_kinetic: float = 0.0
    zeta_internal: float = 1.0  # bond damping ratio
    zeta_global: float = 0.0  # damping to ground ("slow" damping)
    zeta_collision: float = 0.0  # floor and self-contact damping
    color: tuple[float, float, float, float] = (0.5, 0.5, 0.5, 1.0)  # RGBA in [0, 1]
    model: str = "linear"
    fail_stress: float | None = None  # Pa; None means the material never fails
    yield_stress: float | None = None  # Pa, bilinear model
    plastic_modulus: float | None = None  # Pa, bilinear model
    strain_data: tuple[float, ...] = field(default=())  # data-curve model, starts at 0
    stress_data: tuple[float, ...] = field(default=())  # Pa

    @property
    def is_linear(self) -> bool:
        """True for a model without plasticity (linear, or a data curve of one segment)."""
        return self.model in ("linear", "linear_failure") or len(curve_points(self)[0]) <= 2

    def validate(self, where: str = "material") -> Material:
        """Checks every field is a finite number inside MATERIAL_RANGES; raises SceneError naming the
        field. Returns self for chaining."""
        for name in ("youngs_modulus", "poissons_ratio", "density", "cte", "temp_phase", "mu_static",
                     "mu_kinetic", "zeta_internal", "zeta_global", "zeta_collision"):
            _check_finite(self, where, name, getattr(self, name))
        for name in ("fail_stress", "yield_stress", "plastic_modulus"):
            if getattr(self, name) is not None:
                _check_finite(self, where, name, getattr(self, name))
        for name in ("strain_data", "stress_data", "color"):
            for i, value in enumerate(getattr(self, name)):
                _check_finite(self, where, f"{name}[{i}]", value)
        checks = [
            ("youngs_modulus", self.youngs_modulus > 0, "must be > 0"),
            ("density", self.density > 0, "must be > 0"),
            ("poissons_ratio", 0.0 <= self.poissons_ratio < 0.5, "must be in [0, 0.5)"),
            *((name, getattr(self, name) >= 0, "must be >= 0")
              for name in ("mu_static", "mu_kinetic", "zeta_internal", "zeta_global", "zeta_collision")),
        ]
        for name, ok, why in checks:
            if not ok:
                raise SceneError(f"{where} '{self.name}': {name} = {getattr(self, name)!r} {why}")
        for name, (lo, hi, unit) in MATERIAL_RANGES.items():
            value = getattr(self, name)
            if not lo <= value <= hi:
                raise SceneError(f"{where} '{self.name}': {name} = {value!r} is outside the range "
                                 f"[{lo:g}, {hi:g}]{' ' + unit if unit else ''} the engine accepts")
        for name in ("yield_stress", "plastic_modulus"):
            if getattr(self, name) is not None and getattr(self, name) < 0:
                raise SceneError(f"{where} '{self.name}': {name} = {getattr(self, name)!r} must be >= 0")
        if len(self.strain_data) != len(self.stress_data):
            raise SceneError(f"{where} '{self.name}': strain_data has {len(self.strain_data)} values, "
                             f"stress_data {len(self.stress_data)}")
        if self.model not in MATERIAL_MODELS:
            raise SceneError(f"{where} '{self.name}': model = {self.model!r} must be one of "
                             f"{MATERIAL_MODELS}")
        _check_model(self, f"{where} '{self.name}'")
        return self

    def with_(self, **changes) -> Material:
        """Returns a copy with some fields changed."""
        return replace(self, **changes)


def _check_finite(m: Material, where: str, name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SceneError(f"{where} '{m.name}': {name} = {value!r} is not a finite number")


def _check_model(m: Material, where: str) -> None:
    """The stress-strain model's own rules (Voxelyze's setModel* checks); SceneError naming the field."""
    if m.fail_stress is not None and not m.fail_stress > 0:
        raise SceneError(f"{where}: fail_stress = {m.fail_stress!r} must be > 0 (or absent: never fails)")
    if m.model == "linear_failure" and m.fail_stress is None:
        raise SceneError(f"{where}: model 'linear_failure' needs fail_stress")
    if m.model == "bilinear":
        if m.yield_stress is None or not m.yield_stress > 0:
            raise SceneError(f"{where}: model 'bilinear' needs yield_stress > 0, got {m.yield_stress!r}")
        if m.plastic_modulus is None or not 0 < m.plastic_modulus < m.youngs_modulus:
            raise SceneError(f"{where}: model 'bilinear' needs 0 < plastic_modulus < youngs_modulus "
                             f"({m.youngs_modulus!r}), got {m.plastic_modulus!r}")
        if m.fail_stress is not None and not m.fail_stress > m.yield_stress:
            raise SceneError(f"{where}: fail_stress = {m.fail_stress!r} must exceed yield_stress = {m.yield_stress!r}")
    if m.model == "data":
        strains, stresses = _data_points(m)
        if not strains:
            raise SceneError(f"{where}: model 'data' needs strain_data and stress_data beyond (0, 0)")
        if not (strains[0] > 0 and stresses[0] > 0):
            raise SceneError(f"{where}: the first data point ({strains[0]!r}, {stresses[0]!r}) after (0, 0) "
                             "must have strain and stress > 0")
        e0 = stresses[0] / strains[0]
        for i in range(1, len(strains)):
            if not strains[i] > strains[i - 1]:
                raise SceneError(f"{where}: strain_data must increase, but {strains[i]!r} follows {strains[i - 1]!r}")
            slope = (stresses[i] - stresses[i - 1]) / (strains[i] - strains[i - 1])
            if slope > e0 * (1 + 1e-6):
                raise SceneError(f"{where}: the data curve's slope {slope:.6g} Pa at strain {strains[i]!r} "
                                 f"exceeds its first slope {e0:.6g} Pa (Voxelyze rejects such curves)")
        if abs(e0 - m.youngs_modulus) > 1e-4 * e0:
            raise SceneError(f"{where}: youngs_modulus = {m.youngs_modulus!r} but the data curve's first slope "
                             f"is {e0:.9g} Pa; give youngs_modulus = {e0:.9g} (Voxelyze takes E from the curve)")


def _data_points(m: Material) -> tuple[list[float], list[float]]:
    """The data curve without a leading (0, 0) (Voxelyze's setModel drops it)."""
    strains, stresses = list(m.strain_data), list(m.stress_data)
    if strains and strains[0] == 0 and stresses[0] == 0:
        strains, stresses = strains[1:], stresses[1:]
    return strains, stresses


def _f32(x: float) -> float:
    import numpy as np

    return float(np.float32(x))


def curve_points(m: Material) -> tuple[list[float], list[float]]:
    """The material's stress-strain curve as Voxelyze's setModel* stores it: points from (0, 0),
    float32. A linear model gets one segment to its failure point, or to a dummy 1 MPa without one
    (setModelLinear); a bilinear one ends at its failure point, or at 3 yield_stress without one
    (setModelBilinear)."""
    e = _f32(m.youngs_modulus)
    if m.model in ("linear", "linear_failure"):
        fail = _f32(m.fail_stress) if m.fail_stress is not None else 1e6
        return [0.0, _f32(fail / e)], [0.0, fail]
    if m.model == "bilinear":
        assert m.yield_stress is not None and m.plastic_modulus is not None  # validate() requires both
        ys, ep = _f32(m.yield_stress), _f32(m.plastic_modulus)
        eps_y = _f32(ys / e)
        fail = _f32(m.fail_stress) if m.fail_stress is not None else _f32(3 * ys)
        b = _f32(ys - _f32(ep * eps_y))
        return [0.0, eps_y, _f32((fail - b) / ep)], [0.0, ys, fail]
    strains, stresses = _data_points(m)
    return [0.0] + [_f32(v) for v in strains], [0.0] + [_f32(v) for v in stresses]


def curve_modulus(strains, stresses, strain: float) -> float:
    """Slope of the curve at `strain` (CVX_Material::modulus): E at or below the first point."""
    n = len(strains)
    if n <= 2 or strain <= strains[1]:
        return stresses[1] / strains[1]
    for i in range(2, n):
        if strain <= strains[i] or i == n - 1:
            return (stresses[i] - stresses[i - 1]) / (strains[i] - strains[i - 1])
    raise AssertionError("unreachable")


def curve_stress(strains, stresses, strain: float) -> float:
    """Stress on the curve at `strain` (nu = 0): linear at or below the first point, the last
    segment extrapolated beyond the last."""
    n = len(strains)
    if n <= 2 or strain <= strains[1]:
        return stresses[1] / strains[1] * strain
    for i in range(2, n):
        if strain <= strains[i] or i == n - 1:
            frac = (strain - strains[i - 1]) / (strains[i] - strains[i - 1])
            return stresses[i - 1] + frac * (stresses[i] - stresses[i - 1])
    raise AssertionError("unreachable")


def curve_strain(strains, stresses, stress: float) -> float:
    """The strain at which the curve reaches `stress` (CVX_Material::strain)."""
    n = len(strains)
    if n <= 2 or stress <= stresses[1]:
        return stress / (stresses[1] / strains[1])
    for i in range(2, n):
        if stress <= stresses[i] or i == n - 1:
            frac = (stress - stresses[i - 1]) / (stresses[i] - stresses[i - 1])
            return strains[i - 1] + frac * (strains[i] - strains[i - 1])
    raise AssertionError("unreachable")


def composite_curve(a: Material, b: Material) -> tuple[list[float], list[float]]:
    """The curve of a link between materials a and b (CVX_MaterialLink::updateAll, section 2.2):
    the two sets of breakpoints merged in ascending order, each composite segment's slope the
    harmonic mean of the two moduli just below its end (springs in series); it ends where either
    curve ends (beyond, its last segment is extrapolated)."""
    s1, t1 = curve_points(a)
    s2, t2 = curve_points(b)
    strains, stresses = [0.0], [0.0]
    i1 = i2 = 1
    while i1 < len(s1) and i2 < len(s2):
        strain = min(s1[i1], s2[i2])
        if strain == s1[i1]:
            i1 += 1
        if strain == s2[i2]:
            i2 += 1
        m1 = curve_modulus(s1, t1, _f32(strain - FLT_EPSILON))
        m2 = curve_modulus(s2, t2, _f32(strain - FLT_EPSILON))
        modulus = _f32(2.0 * m1 * m2 / (m1 + m2))
        stresses.append(_f32(stresses[-1] + modulus * (strain - strains[-1])))
        strains.append(strain)
    return strains, stresses
