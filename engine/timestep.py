"""Provides the time-step rules: Voxelyze's recommended step and voxevo's safe default (section 10).

The reference rule, 1 / (2 pi max_links sqrt(k_axial / m_min)), looks at axial link stiffness only. It
leaves almost no margin in 3-D with bond damping and ignores contact stiffness (2 E s against the
floor and between voxels), so stiff voxels on a floor never settle at 1x. The safe rule bounds the
highest frequency and the damping of each voxel's degrees of freedom and keeps a margin inside the
stability limit of semi-implicit Euler with explicit damping.
"""

from __future__ import annotations

import math

import numpy as np

from engine.layout import ML_A1, ML_AREA, ML_EHAT, ML_NU, MV_C_COLL, MV_CTE, MV_K_PEN, MV_MASS, MV_ZETA_INT

F32 = np.float32

# Semi-implicit Euler on x'' = -w^2 x - 2 zeta w x' (damping on the start-of-step velocity) is stable
# for w dt < 2 (sqrt(1 + zeta^2) - zeta). LATTICE_GAIN is a voxel's highest lattice frequency in units
# of sqrt(k_axial / m) and LATTICE_ZETA that mode's damping ratio per unit bond zeta. Both were fitted
# to the measured onset of energy growth of a free 5x5x5 block (random initial velocities, 3000
# steps) at bond zeta 0, 0.1, 0.3, 0.5 and 1: unstable from 3.37, 3.13, 2.33, 1.78 and 1.05 times the
# reference step; the fit predicts >= 2.92, 2.21, 1.72 and 1.05 (`python -m engine.stability`).
# SAFETY is the margin kept below that onset.
LATTICE_GAIN = 3.73
LATTICE_ZETA = 1.44
SAFETY = 0.75


def axial_stiffness(mat_link) -> np.ndarray:
    """Per link material, CVX_Link::axialStiffness at reset (N/m): a1 = E s, or with volume effects
    (nu != 0) E-hat A / L0 = E s / ((1 - 2 nu)(1 + nu)), the stiffness of a laterally confined link."""
    k = mat_link[:, ML_A1].copy()
    poisson = mat_link[:, ML_NU] != 0.0
    if poisson.any():
        area = mat_link[poisson, ML_AREA]
        k[poisson] = (mat_link[poisson, ML_EHAT] * area).astype(F32) / np.sqrt(area)
    return k.astype(F32).astype(np.float64)


def reference_time_step(mat_voxel, mat_link, voxel_mat, link_ends, link_mat) -> float:
    """Voxelyze's recommendedTimeStep: per-link max of k_axial / min(m_neg, m_pos), in float32."""
    if len(link_ends) == 0:
        e_s_over_m = (mat_voxel[:, MV_K_PEN] / 2.0).astype(F32) / mat_voxel[:, MV_MASS].astype(F32)
        w2 = float(e_s_over_m[voxel_mat].max())
    else:
        m_min = np.minimum(mat_voxel[voxel_mat[link_ends[:, 0]], MV_MASS],
                           mat_voxel[voxel_mat[link_ends[:, 1]], MV_MASS])
        w2 = float((axial_stiffness(mat_link)[link_mat].astype(F32) / m_min.astype(F32)).max())
    if w2 <= 0:
        return 0.0
    return float(F32(1.0) / (F32(6.283185) * F32(math.sqrt(F32(w2)))))


def stable_product(zeta: float) -> float:
    """Largest w dt for which semi-implicit Euler with explicit damping ratio zeta is stable."""
    return 2.0 * (math.sqrt(1.0 + zeta * zeta) - zeta)


def safe_time_step(mat_voxel, mat_link, voxel_mat, voxel_links, link_ends, link_mat, scene) -> float:
    """voxevo's default step: each voxel's lattice and contact modes stay inside the stability limit.

    Lattice mode of a voxel: w^2 = LATTICE_GAIN^2 * max over its links of a1 / m (a1 raised by
    s / L0 for links that contract under the scene's actuation), damped with
    LATTICE_ZETA * zeta_internal. Contact mode (floor or self-collision on): w^2 = (k_pen + the
    lattice bound) / m with the contact damping ratio zeta_c / sqrt(2). Capped at the reference step.
    """
    m = mat_voxel[voxel_mat, MV_MASS]
    k_link = np.zeros(len(voxel_mat))
    if len(link_ends):
        # axial stiffness is E s^2 / L0: a link whose voxels contract under actuation stiffens
        shrink = _min_size_factor(mat_voxel, scene)[voxel_mat]
        rest_min = 0.5 * (shrink[link_ends[:, 0]] + shrink[link_ends[:, 1]])
        a1 = axial_stiffness(mat_link)[link_mat] / rest_min
        np.maximum.at(k_link, link_ends[:, 0], a1)
        np.maximum.at(k_link, link_ends[:, 1], a1)
    w2_lattice = LATTICE_GAIN ** 2 * k_link / m
    zeta_lat = LATTICE_ZETA * mat_voxel[voxel_mat, MV_ZETA_INT]
    limits = [stable_product(z) / math.sqrt(w2) for z, w2 in _distinct(zeta_lat, w2_lattice) if w2 > 0]
    if scene.floor or scene.collisions:
        kpen = mat_voxel[voxel_mat, MV_K_PEN]
        w2c = kpen / m + w2_lattice
        zeta_c = mat_voxel[voxel_mat, MV_C_COLL] / (2.0 * np.sqrt(m * kpen))
        limits += [stable_product(z) / math.sqrt(w2) for z, w2 in _distinct(zeta_c, w2c)]
    ref = reference_time_step(mat_voxel, mat_link, voxel_mat, link_ends, link_mat)
    if not limits:
        return ref
    # never above the reference step: undamped scenes could go ~2.5x further and stay stable, but
    # their energy error grows with dt, and the reference step is what users of Voxelyze know
    return float(min(SAFETY * min(limits), ref))


def step_warning(scene, model) -> str | None:
    """A warning when a scene's own step (its rule times dt_frac) is past the safe rule's limit.

    A VXA file runs at its tool's step, DtFrac times the reference step, which can exceed what
    voxevo's safe rule allows (evosoro's DtFrac 0.9 is above it for most scenes). The run goes on at
    that step, as the tool ran it; divergence detection stops it if it blows up. Returns None for a
    step within the limit (always so on the safe rule with dt_frac <= 1, which skips the check).
    """
    if scene.dt_rule == "safe" and scene.dt_frac <= 1.0:
        return None
    safe = safe_time_step(model.mat_voxel, model.mat_link, model.voxel_mat, model.voxel_links,
                          model.link_ends, model.link_mat, scene)
    if not model.dt > safe * (1.0 + 1e-12):
        return None
    rule = "the reference (VoxCAD recommended) step" if scene.dt_rule == "reference" else "the safe step"
    return (f"time step {model.dt:.4g} s ({scene.dt_frac:g} x {rule}, {model.dt_reference:.4g} s reference) "
            f"is {model.dt / safe:.2f}x voxevo's safe limit {safe:.4g} s; running at it as the file asks, "
            f"with divergence detection on (--dt-rule safe runs {scene.dt_frac:g} x the safe step)")


def _min_size_factor(mat_voxel, scene) -> np.ndarray:
    """Per material, the smallest rest-size factor 1 + CTE T over the actuation's temperature range."""
    act = scene.actuation
    if act is None:
        return np.ones(len(mat_voxel))
    temps = np.array([act.base - abs(act.amplitude), act.base + abs(act.amplitude)])
    if act.contraction_only:
        temps = np.minimum(temps, 0.0)
    factors = 1.0 + mat_voxel[:, MV_CTE][:, None] * temps[None, :]
    return np.clip(factors.min(axis=1), 0.05, 1.0)


def _distinct(a: np.ndarray, b: np.ndarray):
    """Distinct (a, b) pairs: one limit per material combination, not per voxel."""
    return set(zip(np.asarray(a, np.float64).tolist(), np.asarray(b, np.float64).tolist(), strict=True))


def predicted_onset(zeta: float) -> float:
    """The onset (in reference steps) that LATTICE_GAIN and LATTICE_ZETA predict."""
    return stable_product(LATTICE_ZETA * zeta) / LATTICE_GAIN * 2 * math.pi
