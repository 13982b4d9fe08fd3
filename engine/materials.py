"""Provides Material, the per-voxel material model (physics.md sections 1.3, 2, 12)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from engine.errors import SceneError

# Stress-strain models. Only "linear" is simulated now; the others are accepted by the data model so
# that VXA files carrying them load, and are reported as warnings until their kernels land.
MATERIAL_MODELS = ("linear", "linear_failure", "bilinear", "data")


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
    stress_data: tuple[float, ...] = field(default=())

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
        return self

    def with_(self, **changes) -> Material:
        """Returns a copy with some fields changed."""
        return replace(self, **changes)


def _check_finite(m: Material, where: str, name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SceneError(f"{where} '{m.name}': {name} = {value!r} is not a finite number")
