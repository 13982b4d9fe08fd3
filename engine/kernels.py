"""Provides the Numba kernels of one time step: links, temperatures, contacts and voxels.

Kernels follow Voxelyze's doTimeStep (physics.md section 3): every link computes its forces from the
state at the end of the previous step; then every voxel gathers the forces of its own <= 6 links and
integrates. In a fluid (F_DRAG) every voxel first writes its corners (`_voxel_corners`), and each
voxel's drag gathers the surface mesh from its neighbours' corners (`_surface_drag`). Nothing writes
another element's data, so the loops can run in `prange` without races. Element functions
(`_link_forces`, `_voxel_step`) are shared by the single-scene driver, which runs them in parallel
over elements, and the batch driver, which runs whole robots in parallel. They take arrays, inputs
first and outputs last: the drivers' passes take the grouped Model and State (engine.model) and bind
the arrays they need before their element loops, because an array taken out of a tuple inside a hot
loop costs a reference-count update per element.

Each takes `features`, the scene's feature bits (layout.F_*). The drivers pass it as a Numba literal,
so every `if features & F_...` is decided at compile time: a scene without a floor runs kernels with
no floor code, one material runs kernels without per-element material lookups, and so on.
"""

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from engine.jit import NJ as _NJ  # registers the kernel sources' cache stamp (engine.jit)
from engine.jit import only_with
from engine.layout import (
    F_COLLIDE,
    F_CVXS_BOND_MODE,
    F_CVXS_CONTACT,
    F_CVXS_FRICTION,
    F_CVXS_STRAIN,
    F_DRAG,
    F_FIXED,
    F_FLOOR,
    F_GRAVITY,
    F_LOADS,
    F_MULTI,
    F_NONLINEAR,
    F_POISSON,
    F_THERMAL,
    LF_FAILED,
    LF_LARGE,
    LF_VEL_VALID,
    LS_ANG1,
    LS_ANG2,
    LS_AREA,
    LS_MAX_STRAIN,
    LS_OFFSET,
    LS_POS2,
    LS_STRAIN,
    LS_TSUM,
    MAX_CURVE_POINTS,
    ML_A2,
    ML_AREA,
    ML_B1,
    ML_B2,
    ML_B3,
    ML_CURVE,
    ML_E,
    ML_EHAT,
    ML_FAIL_STRAIN,
    ML_NPTS,
    ML_NU,
    ML_SA1,
    ML_SA2,
    ML_SB1,
    ML_SB2,
    ML_SB3,
    MV_C_BOND,
    MV_C_COLL,
    MV_C_GLOBAL_LIN,
    MV_C_GLOBAL_ROT,
    MV_CTE,
    MV_CVXS_BOND_MODE,
    MV_CVXS_CONTACT,
    MV_CVXS_STRAIN,
    MV_E,
    MV_INV_INERTIA,
    MV_INV_MASS,
    MV_K_PEN,
    MV_MASS,
    MV_MU_K,
    MV_MU_S,
    MV_NU,
    MV_WEIGHT,
    RP_AMPLITUDE,
    RP_BASE,
    RP_CLOCK0,
    RP_CONTRACT_ONLY,
    RP_CVXS_FRICTION,
    RP_DRAG,
    RP_DT,
    RP_FLOOR,
    RP_GRAVITY,
    RP_MAX_LEN,
    RP_PERIOD,
    RP_START,
    RP_VOXEL_SIZE,
    RR_V0,
    RR_V1,
    VE_DISP,
    VE_FORCE,
    VE_MOMENT,
    VE_ROT,
)
from engine.model import S_VOXEL_LEN, S_VOXEL_TEMP
from engine.quat import align_to_x, from_rotvec, qmul, qrot, qrot_inv, to_axis_original, to_axis_x, to_rotvec

TWO_PI = 2.0 * math.pi


def _f32(x):
    return np.float32(x)


f32 = njit(inline="always", cache=True)(_f32)


@intrinsic
def fma(typingctx, a, b, c):
    """a * b + c with one rounding (llvm.fma), for float64 arguments.

    The kernels are compiled with FMA contraction, which LLVM applies only to a product with a
    single use. Where two ends of a link share a constant in one kernel variant and not in another
    (one material against several), the shared product would be fused in one and not the other;
    writing those sums as explicit fma keeps every variant's numbers bit for bit the same.
    """
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
        return builder.call(fn, args)

    return sig, codegen


@njit(**_NJ)
def _set_temperatures(r, t, model, state):
    """Temperatures of robot r's voxels at time t (state.voxel_temp) and their length factors
    (state.voxel_len, also read: the last length factor, for the cap), from its parameter row.

    T_v = base + A sin(2 pi ((t - origin) / P + phase_v)) from t >= `start`, T = base before it
    (section 11), and each voxel's length factor 1 + cte T (float32, as Voxelyze keeps it), which is
    all that the step kernels read of T.

    `origin` is the actuation clock's zero (Actuation.clock_origin): 0 on VoxCAD's absolute clock,
    where a switch-on at InitCmTime lands mid-cycle, or `start` on the from-start clock.
    voxel_phase[v] holds (cos, sin) of 2 pi phase_v: the sine of the sum is expanded, so one sine and
    one cosine per call serve every voxel (and the phase is not rounded into a growing argument).

    `max_len` > 0 caps the length factor as evosoro's CVXS_Voxel::EulerStep caps a voxel's scale at
    (1 + GrowthAmplitude) x nominal (Actuation.max_length_factor; 0: no cap): a factor that would
    rise above the cap keeps its last value (voxel_len[i] from the previous step), so a voxel already
    over the cap may stay there and shrink, and one rising across it stops at its last value below
    the cap, not at the cap itself.
    """
    p = model.robot_param[r]
    v0, v1 = model.robot_range[r, RR_V0], model.robot_range[r, RR_V1]
    amplitude, period, base, start, origin = p[RP_AMPLITUDE], p[RP_PERIOD], p[RP_BASE], p[RP_START], p[RP_CLOCK0]
    contraction_only = p[RP_CONTRACT_ONLY] != 0.0
    max_len = p[RP_MAX_LEN]
    voxel_phase, voxel_mat, mat_voxel = model.voxel_phase, model.voxel_mat, model.mat_voxel
    voxel_temp = state[S_VOXEL_TEMP]
    voxel_len = state[S_VOXEL_LEN]
    capped = max_len > 0.0
    on = t >= start
    sa = 0.0
    ca = 0.0
    if on:
        arg = TWO_PI * ((t - origin) / period)
        sa = amplitude * math.sin(arg)
        ca = amplitude * math.cos(arg)
    for i in range(v0, v1):
        temp = base
        if on:
            temp = base + (sa * voxel_phase[i, 0] + ca * voxel_phase[i, 1])
        if contraction_only and temp > 0.0:
            temp = 0.0
        voxel_temp[i] = temp
        factor = 1.0 + mat_voxel[voxel_mat[i], MV_CTE] * temp
        if capped and factor > max_len and factor > voxel_len[i]:
            factor = voxel_len[i]  # held at its last value (exact: a float32 round trip)
        voxel_len[i] = f32(factor)


# CVXS_BondInternal's small-angle limits (PREC_MED, evosoro's build): the relative rotation of the two
# voxels (quaternion w of 0.0173 rad, 1.1 x that to leave), the turn (|y| + |z|) / x (0.05, 1.1 x) and
# the extension x / L0 (1.3, 1.1 x)
CVXS_SMALL_W = math.cos(0.5 * 1.732e-2)
CVXS_SMALLISH_W = math.cos(0.5 * 1.1 * 1.732e-2)


@only_with(F_CVXS_BOND_MODE, absent=False)
@njit(inline="always", **_NJ)
def _cvxs_large(features, large, dx, side, rest, q2w):
    """Whether a link is in large-angle mode after this step by CVXS_BondInternal::CalcLinForce's rule:
    a large link turns small when the relative rotation, the turn and the extension are all under
    their limits; a small one turns large when any passes 1.1 x its limit. Voxelyze 0.9 tests the
    turn and |1 - x / L0| only."""
    turn = side / dx if dx != 0.0 else math.inf
    perc = dx / rest
    if large:
        return not (q2w > CVXS_SMALL_W and turn < 0.05 and perc < 1.3)
    return not (q2w > CVXS_SMALLISH_W) or turn > 0.055 or perc > 1.43


@njit(inline="always", **_NJ)
def _link_forces(k, features, voxel_pos, voxel_q, voxel_len, voxel_mat, mat_voxel, link_ends, link_mat,
                 mat_link, voxel_size,
                 # outputs
                 link_state, link_flags, link_out):
    """Beam forces and moments of link k in each end's local frame (sections 4.1-4.6).

    link_out[k] rows: force on neg, force on pos, moment on neg, moment on pos.

    Under the CVXS mode rule (F_CVXS_BOND_MODE) a link whose mode changes takes no damping in that
    step and keeps the kinematics of the step before, so the next step damps the difference across
    two steps and both modes' bond frames: CVXS_BondInternal::UpdateBond skips AddDampForces in the
    step of a change, and with it the update of _LastPos2, _LastAngle1 and _LastAngle2.
    """
    n, p, axis = link_ends[k, 0], link_ends[k, 1], link_ends[k, 2]
    if features & F_MULTI:
        ml = link_mat[k]
        mn, mp = voxel_mat[n], voxel_mat[p]
    else:  # one material: one composite row, the same constants for every link
        ml = link_mat[0]
        mn = voxel_mat[0]
        mp = mn
    if features & F_THERMAL:
        # thermal rest length L0 = (b_neg + b_pos) / 2, b = s (1 + cte T) with the factor in float
        rest = 0.5 * voxel_size * (voxel_len[n] + voxel_len[p])
    else:
        rest = voxel_size  # the same value the thermal formula gives at T = 0
    # into the bond frame (section 4.1)
    dx, dy, dz = to_axis_x(axis, voxel_pos[p, 0] - voxel_pos[n, 0], voxel_pos[p, 1] - voxel_pos[n, 1],
                           voxel_pos[p, 2] - voxel_pos[n, 2])
    ax, ay, az = to_axis_x(axis, voxel_q[n, 1], voxel_q[n, 2], voxel_q[n, 3])
    bx, by, bz = to_axis_x(axis, voxel_q[p, 1], voxel_q[p, 2], voxel_q[p, 3])
    aw, bw = voxel_q[n, 0], voxel_q[p, 0]
    dx, dy, dz = qrot_inv(aw, ax, ay, az, dx, dy, dz)
    q2w, q2x, q2y, q2z = qmul(aw, -ax, -ay, -az, bw, bx, by, bz)
    flags = link_flags[k]
    large = (flags & LF_LARGE) != 0
    # mode hysteresis on turn = (|dy| + |dz|) / dx (no abs on dx: an inverted link reads as small,
    # section 17) and ext = |1 - dx / L0|, both in float. A small link far inside the limits skips
    # the two divisions: side < 0.059 dx and |dx - L0| < 0.59 L0 cannot round to past 0.06 or 0.6; a
    # large one with side > 0.051 dx cannot round to under 0.05.
    side = abs(dz) + abs(dy)
    switched = False  # CVXS rule: the mode changed this step
    if (features & F_CVXS_BOND_MODE) and mat_voxel[mn, MV_CVXS_BOND_MODE] != 0.0:
        if _cvxs_large(features, large, dx, side, rest, q2w) != large:
            large = not large
            flags = (flags | LF_LARGE) if large else (flags & ~LF_LARGE)
            switched = True
    elif large:
        if not (dx > 0.0 and side > 0.051 * dx):  # else turn > 0.05 for sure: it stays large
            turn = f32(side / dx)
            ext = f32(abs(1.0 - dx / rest))
            if turn < 0.05 and ext < 0.5:
                large = False
                flags = flags & ~(LF_LARGE | LF_VEL_VALID)
    elif not (dx > 0.0 and side < 0.059 * dx and abs(dx - rest) < 0.59 * rest):
        turn = f32(side / dx)
        ext = f32(abs(1.0 - dx / rest))
        if turn > 0.06 or ext > 0.6:
            large = True
            flags = (flags | LF_LARGE) & ~LF_VEL_VALID
    if large:
        q1w, q1x, q1y, q1z = align_to_x(dx, dy, dz)
        q2w, q2x, q2y, q2z = qmul(q1w, q1x, q1y, q1z, q2w, q2x, q2y, q2z)
        x = math.sqrt(dx * dx + dy * dy + dz * dz) - rest
        y = 0.0
        z = 0.0
        t1x, t1y, t1z = to_rotvec(q1w, q1x, q1y, q1z)
    else:
        q1w, q1x, q1y, q1z = 1.0, 0.0, 0.0, 0.0
        x, y, z = dx - rest, dy, dz
        t1x, t1y, t1z = 0.0, 0.0, 0.0
    t2x, t2y, t2z = to_rotvec(q2w, q2x, q2y, q2z)
    st = link_state
    # half finite differences: the velocity at the link centre (section 4.2)
    ddx, ddy, ddz = 0.5 * (x - st[k, LS_POS2]), 0.5 * (y - st[k, LS_POS2 + 1]), 0.5 * (z - st[k, LS_POS2 + 2])
    d1x, d1y, d1z = 0.5 * (t1x - st[k, LS_ANG1]), 0.5 * (t1y - st[k, LS_ANG1 + 1]), 0.5 * (t1z - st[k, LS_ANG1 + 2])
    d2x, d2y, d2z = 0.5 * (t2x - st[k, LS_ANG2]), 0.5 * (t2y - st[k, LS_ANG2 + 1]), 0.5 * (t2z - st[k, LS_ANG2 + 2])
    if not switched:
        st[k, LS_POS2], st[k, LS_POS2 + 1], st[k, LS_POS2 + 2] = x, y, z
        st[k, LS_ANG1], st[k, LS_ANG1 + 1], st[k, LS_ANG1 + 2] = t1x, t1y, t1z
        st[k, LS_ANG2], st[k, LS_ANG2 + 1], st[k, LS_ANG2 + 2] = t2x, t2y, t2z
    if (features & F_CVXS_STRAIN) and mat_voxel[mn, MV_CVXS_STRAIN] != 0.0:
        strain = float(f32(x / voxel_size))  # CVXS_BondInternal: (l - L0) over the nominal length
    else:
        strain = float(f32(x / rest))
    st[k, LS_STRAIN] = strain
    # volume effects and plasticity are decided per link material at run time, so a scene that
    # compiles them in with nu = 0 or linear materials takes the plain path below, bit for bit
    poisson = (features & F_POISSON) != 0 and mat_link[ml, ML_NU] != 0.0
    plastic = (features & F_NONLINEAR) != 0 and mat_link[ml, ML_NPTS] > 0.0
    stress = 0.0
    if plastic:
        stress = _plastic_stress(features, k, ml, strain, poisson, mat_link, link_state)
    elif strain > st[k, LS_MAX_STRAIN]:
        st[k, LS_MAX_STRAIN] = strain
    fail = mat_link[ml, ML_FAIL_STRAIN]
    if (flags & LF_FAILED) != 0 or (fail >= 0.0 and st[k, LS_MAX_STRAIN] > fail):
        link_flags[k] = flags | LF_FAILED
        for r in range(4):
            for c in range(3):
                link_out[k, r, c] = 0.0
        return
    m = mat_link
    if poisson or plastic:
        if not plastic:
            stress = _poisson_stress(m[ml, ML_EHAT], m[ml, ML_NU], strain, st[k, LS_TSUM])
        area = st[k, LS_AREA] if poisson else m[ml, ML_AREA]  # the Poisson-corrected area (11.3)
        fx = float(f32(stress * area))
    else:
        fx = float(f32(f32(m[ml, ML_E] * strain) * m[ml, ML_AREA]))  # sigma(eps) A, not a1 * delta (section 4.3)
    fy = m[ml, ML_B1] * y - m[ml, ML_B2] * (t1z + t2z)
    fz = m[ml, ML_B1] * z + m[ml, ML_B2] * (t1y + t2y)
    fpx, fpy, fpz = -fx, -fy, -fz
    mnx = m[ml, ML_A2] * (t2x - t1x)
    mny = -m[ml, ML_B2] * z - m[ml, ML_B3] * (2.0 * t1y + t2y)
    mnz = m[ml, ML_B2] * y - m[ml, ML_B3] * (2.0 * t1z + t2z)
    mpx = m[ml, ML_A2] * (t1x - t2x)
    mpy = -m[ml, ML_B2] * z - m[ml, ML_B3] * (t1y + 2.0 * t2y)
    mpz = m[ml, ML_B2] * y - m[ml, ML_B3] * (t1z + 2.0 * t2z)
    if switched:
        pass  # no damping in the step of a CVXS mode change (see the docstring)
    elif (flags & LF_VEL_VALID) != 0:
        # bond damping from the bond-frame differences, each end with its own sqrt(m) and zeta (4.5)
        cn = mat_voxel[mn, MV_C_BOND]
        cp = mat_voxel[mp, MV_C_BOND]
        ux = m[ml, ML_SA1] * ddx
        uy = m[ml, ML_SB1] * ddy - m[ml, ML_SB2] * (d1z + d2z)
        uz = m[ml, ML_SB1] * ddz + m[ml, ML_SB2] * (d1y + d2y)
        fx = fma(cn, ux, fx)
        fy = fma(cn, uy, fy)
        fz = fma(cn, uz, fz)
        fpx = fma(-cp, ux, fpx)
        fpy = fma(-cp, uy, fpy)
        fpz = fma(-cp, uz, fpz)
        tors = m[ml, ML_SA2] * (d2x - d1x)
        hn, hp = 0.5 * cn, 0.5 * cp
        mnx = fma(hn, tors, mnx)
        mny -= hn * (m[ml, ML_SB2] * ddz + m[ml, ML_SB3] * (2.0 * d1y + d2y))
        mnz -= hn * (-m[ml, ML_SB2] * ddy + m[ml, ML_SB3] * (2.0 * d1z + d2z))
        mpx = fma(-hp, tors, mpx)
        mpy -= hp * (m[ml, ML_SB2] * ddz + m[ml, ML_SB3] * (d1y + 2.0 * d2y))
        mpz -= hp * (-m[ml, ML_SB2] * ddy + m[ml, ML_SB3] * (d1z + 2.0 * d2z))
    else:
        flags = flags | LF_VEL_VALID
    link_flags[k] = flags
    # back to each end's frame: neg only in large-angle mode, pos always (4.6)
    if large:
        fx, fy, fz = qrot_inv(q1w, q1x, q1y, q1z, fx, fy, fz)
        mnx, mny, mnz = qrot_inv(q1w, q1x, q1y, q1z, mnx, mny, mnz)
    fpx, fpy, fpz = qrot_inv(q2w, q2x, q2y, q2z, fpx, fpy, fpz)
    mpx, mpy, mpz = qrot_inv(q2w, q2x, q2y, q2z, mpx, mpy, mpz)
    link_out[k, 0, 0], link_out[k, 0, 1], link_out[k, 0, 2] = to_axis_original(axis, fx, fy, fz)
    link_out[k, 1, 0], link_out[k, 1, 1], link_out[k, 1, 2] = to_axis_original(axis, fpx, fpy, fpz)
    link_out[k, 2, 0], link_out[k, 2, 1], link_out[k, 2, 2] = to_axis_original(axis, mnx, mny, mnz)
    link_out[k, 3, 0], link_out[k, 3, 1], link_out[k, 3, 2] = to_axis_original(axis, mpx, mpy, mpz)


@njit(inline="always", **_NJ)
def _poisson_stress(e_hat, nu, strain, tsum):
    """Linear stress with volume effects: e_hat ((1 - nu) strain + nu tsum), in float32 (section 4.3)."""
    return float(f32(e_hat * f32(f32(f32(1.0 - nu) * strain) + f32(nu * tsum))))


@njit(inline="always", **_NJ)
def _curve_stress(m, ml, strain, nu, tsum):
    """Stress of link material ml's curve at `strain` (CVX_Material::stress, section 12): linear at
    or below the first breakpoint (compression included), piecewise linear above, the last segment
    extrapolated; with nu != 0 each segment is scaled to its own E-hat and the transverse strains."""
    c = ML_CURVE
    cs = ML_CURVE + MAX_CURVE_POINTS
    if strain <= m[ml, c + 1]:
        if nu == 0.0:
            return float(f32(m[ml, ML_E] * strain))
        return _poisson_stress(m[ml, ML_EHAT], nu, strain, tsum)
    n = int(m[ml, ML_NPTS])
    for i in range(2, n):
        if strain <= m[ml, c + i] or i == n - 1:
            x0, x1 = m[ml, c + i - 1], m[ml, c + i]
            y0, y1 = m[ml, cs + i - 1], m[ml, cs + i]
            basic = f32(y0 + f32(f32(strain - x0) / f32(x1 - x0)) * f32(y1 - y0))
            if nu == 0.0:
                return float(basic)
            modulus = f32(f32(y1 - y0) / f32(x1 - x0))
            mod_hat = f32(modulus / f32(f32(1.0 - 2.0 * nu) * f32(1.0 + nu)))
            eff = f32(basic / modulus)  # the strain at which a line of this slope reaches the stress
            eff_t = f32(tsum * f32(eff / strain))
            return float(f32(mod_hat * f32(f32(f32(1.0 - nu) * eff) + f32(nu * eff_t))))
    return 0.0


@only_with(F_NONLINEAR, absent=0.0)
@njit(inline="always", **_NJ)
def _plastic_stress(features, k, ml, strain, poisson, m, st):
    """Stress of a nonlinear link (CVX_Link::updateStrain, section 12): past its largest strain so
    far it follows the curve and records the plastic offset; below, it unloads along E from that
    offset. Updates LS_MAX_STRAIN and LS_OFFSET."""
    nu = m[ml, ML_NU] if poisson else 0.0
    tsum = st[k, LS_TSUM] if poisson else 0.0
    if strain > st[k, LS_MAX_STRAIN]:
        st[k, LS_MAX_STRAIN] = strain
        stress = _curve_stress(m, ml, strain, nu, tsum)
        if poisson:
            plain = _curve_stress(m, ml, strain, nu, 0.0)
            st[k, LS_OFFSET] = float(f32(strain - f32(plain / f32(m[ml, ML_EHAT] * f32(1.0 - nu)))))
        else:
            st[k, LS_OFFSET] = float(f32(strain - f32(stress / m[ml, ML_E])))
        return stress
    rel = float(f32(strain - st[k, LS_OFFSET]))
    if poisson:
        return _poisson_stress(m[ml, ML_EHAT], nu, rel, tsum)
    return float(f32(m[ml, ML_E] * rel))


@njit(inline="always", **_NJ)
def _axis_strain(i, a, features, voxel_links, link_ends, link_state, voxel_mat, mat_voxel):
    """Mean half-link strain of voxel i along axis a and its number of links there (section 11.3).

    The half-link split uses r = E_pos / E_neg as CVX_Link::axialStrain does: the pos end gets
    2 eps r / (1 + r), the neg end 2 eps / (1 + r) (swapped against the physics, kept as written).
    """
    tot = 0.0
    cnt = 0
    for e in range(2):
        k = voxel_links[i, 2 * a + e]
        if k >= 0:
            strain = link_state[k, LS_STRAIN]
            r = 1.0
            if features & F_MULTI:
                e_pos = mat_voxel[voxel_mat[link_ends[k, 1]], MV_E]
                r = float(f32(e_pos / mat_voxel[voxel_mat[link_ends[k, 0]], MV_E]))
            if e == 1:  # the link in i's negative direction: i is its pos end
                h = f32(f32(f32(2.0 * strain) * r) / f32(1.0 + r))
            else:
                h = f32(f32(2.0 * strain) / f32(1.0 + r))
            tot = float(f32(tot + h))
            cnt += 1
    if cnt == 2:
        tot = float(f32(tot * 0.5))
    return tot, cnt


@njit(inline="always", **_NJ)
def _in_tension(i, a, cnt, features, voxel_dof, voxel_ext):
    """Axis a of voxel i is pulled from both sides: two links, or one and a fixed or loaded end."""
    if cnt == 2:
        return True
    if cnt == 1:
        if (features & F_FIXED) and (voxel_dof[i] >> a) & 1:
            return True
        if (features & F_LOADS) and voxel_ext[i, VE_FORCE + a] != 0.0:
            return True
    return False


@njit(inline="always", **_NJ)
def _poisson_strain(i, nu, features, voxel_links, link_ends, link_state, voxel_mat, mat_voxel, voxel_dof,
                    voxel_ext):
    """Voxel i's strain per axis for the volume effects (CVX_Voxel::strain(true), section 11.3):
    the mean half-link strain on axes in tension; on the others, if any, (1 + sum of the tension
    axes' strains)^-nu - 1."""
    e0, n0 = _axis_strain(i, 0, features, voxel_links, link_ends, link_state, voxel_mat, mat_voxel)
    e1, n1 = _axis_strain(i, 1, features, voxel_links, link_ends, link_state, voxel_mat, mat_voxel)
    e2, n2 = _axis_strain(i, 2, features, voxel_links, link_ends, link_state, voxel_mat, mat_voxel)
    t0 = _in_tension(i, 0, n0, features, voxel_dof, voxel_ext)
    t1 = _in_tension(i, 1, n1, features, voxel_dof, voxel_ext)
    t2 = _in_tension(i, 2, n2, features, voxel_dof, voxel_ext)
    if not (t0 and t1 and t2):
        add = 0.0
        if t0:
            add = float(f32(add + e0))
        if t1:
            add = float(f32(add + e1))
        if t2:
            add = float(f32(add + e2))
        value = float(f32(f32(math.pow(f32(1.0 + add), -nu)) - 1.0))
        if not t0:
            e0 = value
        if not t1:
            e1 = value
        if not t2:
            e2 = value
    return e0, e1, e2


@only_with(F_POISSON)
@njit(inline="always", **_NJ)
def _voxel_poisson(i, features, voxel_links, link_ends, link_state, voxel_mat, mat_voxel, voxel_dof, voxel_ext,
                   # output
                   voxel_pstrain):
    """Voxel i's strain per axis for the volume effects (_poisson_strain), from the link strains of
    this step's link pass, into voxel_pstrain[i] for the transverse pass; nothing for nu = 0.

    The voxel pass calls it, once per voxel: the transverse pass used to work it out at both ends of
    every link, up to six times per voxel. It reads only LS_STRAIN, which the voxel pass does not
    write, and writes only row i: voxels run in any order."""
    mv = voxel_mat[i] if features & F_MULTI else voxel_mat[0]
    nu = mat_voxel[mv, MV_NU]
    if nu != 0.0:
        e0, e1, e2 = _poisson_strain(i, nu, features, voxel_links, link_ends, link_state, voxel_mat, mat_voxel,
                                     voxel_dof, voxel_ext)
        voxel_pstrain[i, 0] = e0
        voxel_pstrain[i, 1] = e1
        voxel_pstrain[i, 2] = e2


@njit(inline="always", **_NJ)
def _voxel_transverse(v, axis, s2, features, voxel_mat, mat_voxel, voxel_pstrain):
    """Voxel v's transverse area and strain sum across a link on `axis` (CVX_Voxel::transverseArea,
    ::transverseStrainSum) from its strains of this step (_voxel_poisson): s^2 and 0 for a material
    with nu = 0."""
    mv = voxel_mat[v] if features & F_MULTI else voxel_mat[0]
    if mat_voxel[mv, MV_NU] == 0.0:
        return s2, 0.0
    if axis == 0:
        eb, ec = voxel_pstrain[v, 1], voxel_pstrain[v, 2]
    elif axis == 1:
        eb, ec = voxel_pstrain[v, 0], voxel_pstrain[v, 2]
    else:
        eb, ec = voxel_pstrain[v, 0], voxel_pstrain[v, 1]
    return float(f32(s2 * (1.0 + eb) * (1.0 + ec))), float(f32(eb + ec))


@njit(inline="always", **_NJ)
def _link_transverse(k, features, voxel_size, link_ends, link_mat, mat_link, voxel_mat, mat_voxel, voxel_pstrain,
                     # outputs
                     link_state):
    """Transverse area and strain sum of link k for its next force pass (CVX_Link::updateTransverseInfo):
    the mean of its two voxels', from their strains of the step just done (voxel_pstrain).

    Voxelyze fills each voxel's Poisson cache lazily inside the link loop, so a link sees this
    step's strains of links earlier in its list and last step's of the rest (a race under OpenMP).
    Here every link sees the last pass's strains of all links: it writes only its own LS_AREA and
    LS_TSUM and reads the voxels' strains, which this pass does not write, so links run in any order.
    """
    ml = link_mat[k] if features & F_MULTI else link_mat[0]
    if mat_link[ml, ML_NU] == 0.0:  # both materials nu = 0: s^2 and 0, the values set at reset
        return
    n, p, axis = link_ends[k, 0], link_ends[k, 1], link_ends[k, 2]
    s32 = f32(voxel_size)
    s2 = float(f32(s32 * s32))
    an, sn = _voxel_transverse(n, axis, s2, features, voxel_mat, mat_voxel, voxel_pstrain)
    ap, sp = _voxel_transverse(p, axis, s2, features, voxel_mat, mat_voxel, voxel_pstrain)
    link_state[k, LS_AREA] = float(f32(0.5 * f32(an + ap)))
    link_state[k, LS_TSUM] = float(f32(0.5 * f32(sn + sp)))


@njit(inline="always", **_NJ)
def _contact_force(si, features, surf_ids, col_nbr, col_count, voxel_pos, voxel_mom, voxel_len, voxel_mat,
                   mat_voxel, voxel_size):
    """Sum of the self-contact forces on surface voxel `si` from its candidate list (section 8.3)."""
    i = surf_ids[si]
    mi = voxel_mat[i] if features & F_MULTI else voxel_mat[0]
    bi = voxel_size * voxel_len[i] if features & F_THERMAL else voxel_size
    sx = 0.0
    sy = 0.0
    sz = 0.0
    cvxs = (features & F_CVXS_CONTACT) != 0 and mat_voxel[mi, MV_CVXS_CONTACT] != 0.0
    for c in range(col_count[si]):
        j = col_nbr[si, c]
        mj = voxel_mat[j] if features & F_MULTI else mi
        rx = voxel_pos[j, 0] - voxel_pos[i, 0]
        ry = voxel_pos[j, 1] - voxel_pos[i, 1]
        rz = voxel_pos[j, 2] - voxel_pos[i, 2]
        dist = math.sqrt(rx * rx + ry * ry + rz * rz)
        bj = voxel_size * voxel_len[j] if features & F_THERMAL else voxel_size
        if (features & F_CVXS_CONTACT) and cvxs:
            # CVXS_BondCollision::CalcContactForce: a sphere of 1.5 voxels, the pair's axial stiffness
            # a1 = E s (E the harmonic mean of the two moduli: half the harmonic mean of 2 E s), undamped
            overlap = 0.75 * (bi + bj) - dist
            if overlap > 0.0 and dist != 0.0:
                f = overlap / (1.0 / mat_voxel[mi, MV_K_PEN] + 1.0 / mat_voxel[mj, MV_K_PEN]) / dist
                sx -= rx * f
                sy -= ry * f
                sz -= rz * f
            continue
        overlap = 0.625 * (bi + bj) - dist
        if overlap <= 0.0 or dist == 0.0:
            continue
        nx, ny, nz = rx / dist, ry / dist, rz / dist
        vapp = ((voxel_mom[i, 0] * mat_voxel[mi, MV_INV_MASS] - voxel_mom[j, 0] * mat_voxel[mj, MV_INV_MASS]) * nx
                + (voxel_mom[i, 1] * mat_voxel[mi, MV_INV_MASS] - voxel_mom[j, 1] * mat_voxel[mj, MV_INV_MASS]) * ny
                + (voxel_mom[i, 2] * mat_voxel[mi, MV_INV_MASS] - voxel_mom[j, 2] * mat_voxel[mj, MV_INV_MASS]) * nz)
        k = 2.0 / (1.0 / mat_voxel[mi, MV_K_PEN] + 1.0 / mat_voxel[mj, MV_K_PEN])
        c = 0.5 * (mat_voxel[mi, MV_C_COLL] + mat_voxel[mj, MV_C_COLL])
        f = k * overlap + c * vapp
        sx -= nx * f  # voxel 1 of the pair receives -f
        sy -= ny * f
        sz -= nz * f
    return sx, sy, sz


@njit(inline="always", **_NJ)
def _voxel_step(i, features, p, voxel_mat, mat_voxel, voxel_links, link_out, voxel_ext, voxel_len, voxel_col,
                voxel_nbr, voxel_corner,
                # outputs
                voxel_pos, voxel_mom, voxel_q, voxel_ang, voxel_static):
    """Semi-implicit Euler for voxel i: momentum first, then position; floor and friction (5-9).
    A voxel with fixed degrees of freedom is then corrected by _fix_voxel (all fixed: not stepped).

    p: the robot's parameter row (dt, voxel size and its own gravity and floor switches: a batch
    mixes robots); the feature bits decide at compile time whether their code exists at all.
    """
    dt = p[RP_DT]
    voxel_size = p[RP_VOXEL_SIZE]
    gravity = p[RP_GRAVITY] != 0.0
    floor = p[RP_FLOOR] != 0.0
    mi = voxel_mat[i] if features & F_MULTI else voxel_mat[0]
    mt = mat_voxel
    ext = voxel_ext
    on_floor = (features & F_FLOOR) != 0 and floor
    # gather the link outputs for this voxel's end: F+ on links in the negative direction (d odd)
    flx = 0.0
    fly = 0.0
    flz = 0.0
    mlx = 0.0
    mly = 0.0
    mlz = 0.0
    for d in range(6):
        k = voxel_links[i, d]
        if k >= 0:
            e = d & 1
            flx += link_out[k, e, 0]
            fly += link_out[k, e, 1]
            flz += link_out[k, e, 2]
            mlx += link_out[k, 2 + e, 0]
            mly += link_out[k, 2 + e, 1]
            mlz += link_out[k, 2 + e, 2]
    qw, qx, qy, qz = voxel_q[i, 0], voxel_q[i, 1], voxel_q[i, 2], voxel_q[i, 3]
    inv_m = mt[mi, MV_INV_MASS]
    vx, vy, vz = voxel_mom[i, 0] * inv_m, voxel_mom[i, 1] * inv_m, voxel_mom[i, 2] * inv_m
    fx, fy, fz = qrot(qw, qx, qy, qz, flx, fly, flz)
    cg = mt[mi, MV_C_GLOBAL_LIN]
    # damping first (contracted into one FMA in every variant), then the optional terms: a term that
    # is compiled in but zero adds exactly nothing, so inert features leave the numbers bit for bit
    fx -= cg * vx
    fy -= cg * vy
    fz -= cg * vz
    if features & F_LOADS:
        fx, fy, fz = fx + ext[i, VE_FORCE], fy + ext[i, VE_FORCE + 1], fz + ext[i, VE_FORCE + 2]
    if features & F_COLLIDE:
        fx, fy, fz = fx + voxel_col[i, 0], fy + voxel_col[i, 1], fz + voxel_col[i, 2]
    if (features & F_GRAVITY) and gravity:
        fz -= mt[mi, MV_WEIGHT]
    if (features & F_DRAG) and p[RP_DRAG] != 0.0:
        dgx, dgy, dgz = _surface_drag(features, i, p[RP_DRAG], vx, vy, vz, voxel_nbr, voxel_corner)
        fx, fy, fz = fx + dgx, fy + dgy, fz + dgz
    # floor contact and Coulomb friction (section 7)
    frx = 0.0
    fry = 0.0
    pen = 0.0
    cvxs = (features & F_CVXS_FRICTION) != 0 and p[RP_CVXS_FRICTION] != 0.0
    if on_floor:
        if features & F_THERMAL:
            pen = float(f32(0.5 * voxel_size * voxel_len[i] - 0.5 * voxel_size - voxel_pos[i, 2]))
        else:
            pen = float(f32(0.0 - voxel_pos[i, 2]))
        if (features & F_CVXS_FRICTION) and cvxs:
            fx, fy, fz, stop = _cvxs_floor(features, pen, dt, mt[mi, MV_MASS], mt[mi, MV_K_PEN], mt[mi, MV_C_COLL],
                                           mt[mi, MV_MU_S], mt[mi, MV_MU_K], vx, vy, vz, fx, fy, fz)
            voxel_static[i] = stop
            if stop:
                voxel_mom[i, 0] = 0.0
                voxel_mom[i, 1] = 0.0
        elif pen >= 0.0:
            normal = float(f32(mt[mi, MV_K_PEN] * pen))
            fz += normal - mt[mi, MV_C_COLL] * vz
            if voxel_static[i]:
                lim = mt[mi, MV_MU_S] * normal
                if fx * fx + fy * fy > lim * lim:
                    voxel_static[i] = False
            else:
                vh = math.sqrt(vx * vx + vy * vy)
                if vh > 0.0:
                    fk = mt[mi, MV_MU_K] * normal
                    frx = -fk * vx / vh
                    fry = -fk * vy / vh
                    fx += frx
                    fy += fry
        else:
            voxel_static[i] = False
    # explicit fma (one rounding, as contraction would give): whether a product is fused must not
    # depend on which features are compiled in (the floor's test reads it a second time)
    px = fma(fx, dt, voxel_mom[i, 0])
    py = fma(fy, dt, voxel_mom[i, 1])
    pz = fma(fz, dt, voxel_mom[i, 2])
    tf = float(f32(dt * inv_m))
    if (features & F_CVXS_FRICTION) and cvxs:
        pass  # _cvxs_floor decided the stop for this step
    elif on_floor and pen >= 0.0:
        # work-energy test: friction would stop the motion -> static (section 7). Voxelyze's test
        # (kin + work <= 0) only catches a voxel that friction slows but does not turn round; when
        # the step's friction impulse mu_k N dt exceeds the momentum, the motion reverses, friction
        # then points along the new displacement (work > 0, which sliding friction cannot do) and
        # the test misses it: the voxel rattles at the Nyquist frequency with |v| -> mu_k N dt / 2m
        # for ever, which bond damping does not remove. A reversed horizontal motion sticks:
        # Coulomb friction holds a voxel whose velocity passes through zero, and the next step's
        # breakaway test frees it if the other forces exceed mu_s N.
        work = frx * (px * tf) + fry * (py * tf)
        kin = (px * px + py * py) * 0.5 * inv_m
        if kin + work <= 0.0 or work > 0.0:
            voxel_static[i] = True
        if voxel_static[i]:
            px = 0.0
            py = 0.0
    elif on_floor:
        voxel_static[i] = False
    voxel_mom[i, 0], voxel_mom[i, 1], voxel_mom[i, 2] = px, py, pz
    voxel_pos[i, 0] = fma(px, tf, voxel_pos[i, 0])
    voxel_pos[i, 1] = fma(py, tf, voxel_pos[i, 1])
    voxel_pos[i, 2] = fma(pz, tf, voxel_pos[i, 2])
    # rotation: h += M dt; q <- exp(h dt / I) q, a left multiplication (omega is global)
    inv_i = mt[mi, MV_INV_INERTIA]
    cr = mt[mi, MV_C_GLOBAL_ROT]
    mx, my, mz = qrot(qw, qx, qy, qz, mlx, mly, mlz)
    hx = voxel_ang[i, 0]
    hy = voxel_ang[i, 1]
    hz = voxel_ang[i, 2]
    if features & F_LOADS:
        mx, my, mz = mx + ext[i, VE_MOMENT], my + ext[i, VE_MOMENT + 1], mz + ext[i, VE_MOMENT + 2]
    hx += (mx - cr * hx * inv_i) * dt
    hy += (my - cr * hy * inv_i) * dt
    hz += (mz - cr * hz * inv_i) * dt
    rf = float(f32(dt * inv_i))
    ew, ex, ey, ez = from_rotvec(hx * rf, hy * rf, hz * rf)
    qw, qx, qy, qz = qmul(ew, ex, ey, ez, qw, qx, qy, qz)
    voxel_ang[i, 0], voxel_ang[i, 1], voxel_ang[i, 2] = hx, hy, hz
    voxel_q[i, 0], voxel_q[i, 1], voxel_q[i, 2], voxel_q[i, 3] = qw, qx, qy, qz


@only_with(F_CVXS_FRICTION, absent=(0.0, 0.0, 0.0, False))
@njit(inline="always", **_NJ)
def _cvxs_floor(features, pen, dt, mass, k_pen, c_coll, mu_s, mu_k, vx, vy, vz, fx, fy, fz):
    """Floor contact by the VoxCAD-era rule (CVXS_Voxel::CalcFloorEffect, evosoro's two engines).

    Returns the force (fx, fy, fz) with the floor's share and whether the voxel stops (static: no
    horizontal force, and its horizontal momentum is zeroed by the caller). A penetrating voxel
    (pen > 0) takes N = k pen and the contact damping c v_z; it is static only when its horizontal
    velocity is exactly zero and the other horizontal forces are under mu_s N; a sliding voxel takes
    mu_k N against its velocity unless that impulse, mu_k N dt, reaches its momentum m |v|, in which
    case it stops. The decision is made afresh each step from the previous step's velocity: no flag
    is carried over (a voxel freed from static friction slides from the next step on).
    """
    if not pen > 0.0:
        return fx, fy, fz, False
    normal = k_pen * pen
    fz += normal - c_coll * vz
    stop = False
    if vx == 0.0 and vy == 0.0:
        stop = math.sqrt(fx * fx + fy * fy) < mu_s * normal
    else:
        vh = math.sqrt(vx * vx + vy * vy)
        fk = mu_k * normal
        if fk * dt < mass * vh:
            fx -= fk * vx / vh
            fy -= fk * vy / vh
        else:
            stop = True
    if stop:
        fx = 0.0
        fy = 0.0
    return fx, fy, fz, stop


# The deformed surface mesh of the fluid drag. A voxel's corner c = cx + 2 cy + 4 cz (cx = 1 on its
# +x side); the voxel at lattice offset (dx, dy, dz) from voxel i is voxel_nbr[i, NBR_SELF + dx + 3 dy + 9 dz].
NBR_SELF = 13


@njit(inline="always", **_NJ)
def _end_strain(k, end, features, link_ends, link_state, voxel_mat, mat_voxel):
    """Strain of link k on its end `end` (0: the neg voxel, 1: the pos voxel), for the mesh corners.

    CVXS_BondInternal::UpdateBondStrain shares a link's strain eps between voxels of different
    moduli so that both carry one stress (linear materials, converged in one refinement): the neg
    end strains 2 E_pos / (E_neg + E_pos) eps, the pos end 2 E_neg / (E_neg + E_pos) eps, the softer
    more; when the moduli differ by 0.05 % of their sum or less (its stopping test), both take eps.
    """
    eps = link_state[k, LS_STRAIN]
    if features & F_MULTI:
        en = mat_voxel[voxel_mat[link_ends[k, 0]], MV_E]
        ep = mat_voxel[voxel_mat[link_ends[k, 1]], MV_E]
        if abs(en - ep) > 0.0005 * (en + ep):
            return 2.0 * (ep if end == 0 else en) / (en + ep) * eps
    return eps


@njit(inline="always", **_NJ)
def _half_extent(i, d, h, features, voxel_links, link_ends, link_state, voxel_mat, mat_voxel):
    """(1 + eps) h on voxel i's side d, eps the strain of its link there (its end d & 1), 0 without one."""
    k = voxel_links[i, d]
    if k < 0:
        return h
    return (1.0 + _end_strain(k, d & 1, features, link_ends, link_state, voxel_mat, mat_voxel)) * h


@only_with(F_DRAG)
@njit(inline="always", **_NJ)
def _voxel_corners(i, features, voxel_size, voxel_links, link_ends, link_state, voxel_mat, mat_voxel, voxel_pos,
                   voxel_q,
                   # outputs
                   voxel_corner):
    """Global positions of voxel i's 8 corners, voxel_corner[i, c] (c = cx + 2 cy + 4 cz), for the drag mesh.

    CVXS_Voxel::CalcTotalForce places the corners at +-(1 + eps) s / 2 along each local axis, eps
    the strain of the voxel's link on that side (_end_strain; 0 without a link) and s the nominal
    size (not the thermal one), turned by the voxel's orientation and added to its position. Called
    before the link pass, so eps is the previous step's strain, as evosoro's corners lag the bonds.
    """
    h = 0.5 * voxel_size
    # half extents on the +x, -x, +y, -y, +z, -z sides
    e0 = _half_extent(i, 0, h, features, voxel_links, link_ends, link_state, voxel_mat, mat_voxel)
    e1 = _half_extent(i, 1, h, features, voxel_links, link_ends, link_state, voxel_mat, mat_voxel)
    e2 = _half_extent(i, 2, h, features, voxel_links, link_ends, link_state, voxel_mat, mat_voxel)
    e3 = _half_extent(i, 3, h, features, voxel_links, link_ends, link_state, voxel_mat, mat_voxel)
    e4 = _half_extent(i, 4, h, features, voxel_links, link_ends, link_state, voxel_mat, mat_voxel)
    e5 = _half_extent(i, 5, h, features, voxel_links, link_ends, link_state, voxel_mat, mat_voxel)
    qw, qx, qy, qz = voxel_q[i, 0], voxel_q[i, 1], voxel_q[i, 2], voxel_q[i, 3]
    for c in range(8):
        ox = e0 if c & 1 else -e1
        oy = e2 if c & 2 else -e3
        oz = e4 if c & 4 else -e5
        rx, ry, rz = qrot(qw, qx, qy, qz, ox, oy, oz)
        voxel_corner[i, c, 0] = voxel_pos[i, 0] + rx
        voxel_corner[i, c, 1] = voxel_pos[i, 1] + ry
        voxel_corner[i, c, 2] = voxel_pos[i, 2] + rz


@njit(inline="always", **_NJ)
def _mesh_vertex(i, c, voxel_nbr, voxel_corner):
    """The surface-mesh vertex at voxel i's corner c: the mean of the corners that the (up to 8)
    voxels sharing that lattice point have there, in voxel order (VX_MeshUtil::GetCurVLoc, weights 1).
    The cell at offset o (o_a in {c_a - 1, c_a}) meets the point at its corner 7 - b, b_a = o_a - c_a + 1."""
    cx, cy, cz = c & 1, (c >> 1) & 1, c >> 2
    sx = 0.0
    sy = 0.0
    sz = 0.0
    n = 0
    for b in range(8):
        j = voxel_nbr[i, (cx + (b & 1)) + 3 * (cy + ((b >> 1) & 1)) + 9 * (cz + (b >> 2))]
        if j >= 0:
            sx += voxel_corner[j, 7 - b, 0]
            sy += voxel_corner[j, 7 - b, 1]
            sz += voxel_corner[j, 7 - b, 2]
            n += 1
    return sx / n, sy / n, sz / n  # n >= 1: voxel i itself (b = 7 - c)


@njit(inline="always", **_NJ)
def _face_corners(d):
    """The corners (a, p, q, r) of voxel i's face d (+x, -x, +y, -y, +z, -z) that make its two mesh
    triangles (a, p, q) and (a, q, r), split on the diagonal a-q from the corner with the two
    in-face coordinates low to the one with both high (VX_MeshUtil::LinkSimVoxels). Their normal
    (p - a) x (q - a), resp. (q - a) x (r - a), points out of the face times (+1, -1, ...)[d]."""
    if d == 0:
        return 1, 3, 7, 5
    if d == 1:
        return 0, 2, 6, 4
    if d == 2:
        return 2, 6, 7, 3
    if d == 3:
        return 0, 4, 5, 1
    if d == 4:
        return 4, 5, 7, 6
    return 0, 1, 3, 2


@njit(inline="always", **_NJ)
def _facet_drag(coef, vx, vy, vz, sign, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Drag on the mesh triangle (a, b, c) of a voxel moving at v: with n the unit normal
    sign (b - a) x (c - a) and A = |(b - a) x (c - a)| / 2, F = -coef A (v . n)^2 n when v . n > 0
    (the facet moves into the fluid), else 0. CVX_Sim::Integrate's facet drag,
    -coef A |v_n|^2 v_n / |v_n| with v_n the projection of v on n, for the facets within 90 degrees of v."""
    ux, uy, uz = bx - ax, by - ay, bz - az
    wx, wy, wz = cx - ax, cy - ay, cz - az
    nx = sign * (uy * wz - uz * wy)
    ny = sign * (uz * wx - ux * wz)
    nz = sign * (ux * wy - uy * wx)
    norm = math.sqrt(nx * nx + ny * ny + nz * nz)
    if norm == 0.0:
        return 0.0, 0.0, 0.0
    nx, ny, nz = nx / norm, ny / norm, nz / norm
    u = vx * nx + vy * ny + vz * nz
    if not u > 0.0:
        return 0.0, 0.0, 0.0
    f = coef * (0.5 * norm) * u * u
    return -f * nx, -f * ny, -f * nz


@only_with(F_DRAG, absent=(0.0, 0.0, 0.0))
@njit(inline="always", **_NJ)
def _surface_drag(features, i, coef, vx, vy, vz, voxel_nbr, voxel_corner):
    """Quadratic fluid drag on voxel i (global frame): its share of evosoro _voxcad_land_water's drag
    on the deformed surface mesh.

    Each face of voxel i whose lattice neighbour is empty is two triangles of the mesh (_face_corners)
    whose vertices are shared with the neighbouring voxels (_mesh_vertex, from the corners the corner
    pass wrote at the start of the step); each triangle takes _facet_drag at voxel i's velocity v,
    coef = Scene.drag (kg/m^3). A rigid, unstrained voxel's face gives -coef s^2 (v . n)^2 n. Voxel i
    only reads: no race with the other voxels of the pass.
    """
    sx = 0.0
    sy = 0.0
    sz = 0.0
    for d in range(6):
        stride = 1 if d < 2 else (3 if d < 4 else 9)
        if voxel_nbr[i, NBR_SELF + stride if (d & 1) == 0 else NBR_SELF - stride] >= 0:
            continue
        sign = 1.0 if (d & 1) == 0 else -1.0
        ca, cp, cq, cr = _face_corners(d)
        ax, ay, az = _mesh_vertex(i, ca, voxel_nbr, voxel_corner)
        px, py, pz = _mesh_vertex(i, cp, voxel_nbr, voxel_corner)
        qx, qy, qz = _mesh_vertex(i, cq, voxel_nbr, voxel_corner)
        rx, ry, rz = _mesh_vertex(i, cr, voxel_nbr, voxel_corner)
        fx, fy, fz = _facet_drag(coef, vx, vy, vz, sign, ax, ay, az, px, py, pz, qx, qy, qz)
        sx, sy, sz = sx + fx, sy + fy, sz + fz
        fx, fy, fz = _facet_drag(coef, vx, vy, vz, sign, ax, ay, az, qx, qy, qz, rx, ry, rz)
        sx, sy, sz = sx + fx, sy + fy, sz + fz
    return sx, sy, sz


@njit(**_NJ)  # not inlined: only fixed voxels call it
def _fix_voxel(i, dof, ext, voxel_rest_pos,
               # outputs (voxel_q and voxel_ang are also read: the free step's result)
               voxel_pos, voxel_mom, voxel_q, voxel_ang):
    """Fixed degrees of freedom of voxel i (bits of dof, section 9.9): all fixed (63), the prescribed
    pose and no motion, in place of a step; else, after its free step, fixed translation axes snap
    to rest + prescribed and fixed rotation components are zeroed."""
    if dof == 63:
        for a in range(3):
            voxel_pos[i, a] = voxel_rest_pos[i, a] + ext[i, VE_DISP + a]
            voxel_mom[i, a] = 0.0
            voxel_ang[i, a] = 0.0
        voxel_q[i, 0], voxel_q[i, 1], voxel_q[i, 2], voxel_q[i, 3] = from_rotvec(
            ext[i, VE_ROT], ext[i, VE_ROT + 1], ext[i, VE_ROT + 2])
        return
    for a in range(3):
        if dof & (1 << a):
            voxel_pos[i, a] = voxel_rest_pos[i, a] + ext[i, VE_DISP + a]
            voxel_mom[i, a] = 0.0
    qw, qx, qy, qz = voxel_q[i, 0], voxel_q[i, 1], voxel_q[i, 2], voxel_q[i, 3]
    hx, hy, hz = voxel_ang[i, 0], voxel_ang[i, 1], voxel_ang[i, 2]
    rot = (dof >> 3) & 7
    if rot == 7:
        qw, qx, qy, qz = from_rotvec(ext[i, VE_ROT], ext[i, VE_ROT + 1], ext[i, VE_ROT + 2])
        hx, hy, hz = 0.0, 0.0, 0.0
    elif rot != 0:
        rx, ry, rz = to_rotvec(qw, qx, qy, qz)
        if rot & 1:
            rx, hx = 0.0, 0.0
        if rot & 2:
            ry, hy = 0.0, 0.0
        if rot & 4:
            rz, hz = 0.0, 0.0
        qw, qx, qy, qz = from_rotvec(rx, ry, rz)
    voxel_ang[i, 0], voxel_ang[i, 1], voxel_ang[i, 2] = hx, hy, hz
    voxel_q[i, 0], voxel_q[i, 1], voxel_q[i, 2], voxel_q[i, 3] = qw, qx, qy, qz
