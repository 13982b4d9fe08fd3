"""Provides Material, the per-voxel material model (physics.md sections 1.3, 2, 12)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from engine.errors import SceneError

# Stress-strain models. Only "linear" is simulated now; the others are accepted by the data model so
# that VXA files carrying them load, and are reported as warnings until their kernels land.
MATERIAL_MODELS = ("linear", "linear_failure", "bilinear", "data")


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
        """Checks ranges; raises SceneError naming the field. Returns self for chaining."""
        checks = [
            ("youngs_modulus", self.youngs_modulus > 0, "must be > 0"),
            ("density", self.density > 0, "must be > 0"),
            ("poissons_ratio", 0.0 <= self.poissons_ratio < 0.5, "must be in [0, 0.5)"),
            ("mu_static", self.mu_static >= 0, "must be >= 0"),
            ("mu_kinetic", self.mu_kinetic >= 0, "must be >= 0"),
            ("zeta_internal", self.zeta_internal >= 0, "must be >= 0"),
            ("zeta_global", self.zeta_global >= 0, "must be >= 0"),
            ("zeta_collision", self.zeta_collision >= 0, "must be >= 0"),
            ("model", self.model in MATERIAL_MODELS, f"must be one of {MATERIAL_MODELS}"),
        ]
        for name in ("youngs_modulus", "poissons_ratio", "density", "cte", "temp_phase", "mu_static",
                     "mu_kinetic", "zeta_internal", "zeta_global", "zeta_collision"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise SceneError(f"{where} '{self.name}': {name} = {value!r} is not a finite number")
        for name, ok, why in checks:
            if not ok:
                raise SceneError(f"{where} '{self.name}': {name} = {getattr(self, name)!r} {why}")
        return self

    def with_(self, **changes) -> Material:
        """Returns a copy with some fields changed."""
        return replace(self, **changes)
