"""Provides scalar quaternion and rotation-vector helpers for the kernels (physics.md section 0).

Quaternions are (w, x, y, z) with the Hamilton product; q maps voxel-local vectors to global ones,
v_g = q v_l q*. All functions take and return scalars or tuples so kernels never allocate.
"""

import math

from numba import njit

from engine.jit import NJ as _NJ  # registers the kernel sources' cache stamp (engine.jit)


@njit(**_NJ)
def qmul(aw, ax, ay, az, bw, bx, by, bz):
    """Hamilton product a b."""
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


@njit(**_NJ)
def qrot(w, x, y, z, vx, vy, vz):
    """Rotates v by q: q v q* (v + 2w (u x v) + 2 u x (u x v), u the vector part)."""
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


@njit(**_NJ)
def qrot_inv(w, x, y, z, vx, vy, vz):
    """Rotates v by the inverse of q: q* v q."""
    return qrot(w, -x, -y, -z, vx, vy, vz)


@njit(**_NJ)
def to_rotvec(w, x, y, z):
    """Quaternion -> rotation vector (Voxelyze's ToRotationVector: no hemisphere fix)."""
    if w >= 1.0:
        # |angle| below about 2.1e-8 rad rounds w to 1; f tends to 2 there. Voxelyze returns 0, a dead zone
        # that makes the coupled shear-bending stiffness of a link non-symmetric and feeds lattice modes
        # of a body at rest (tests/engine/test_settle.py).
        return 2.0 * x, 2.0 * y, 2.0 * z
    if w <= -1.0:
        return 0.0, 0.0, 0.0
    sq = 1.0 - w * w
    if sq < 2.4e-3:
        f = 2.0 * math.sqrt((2.0 - 2.0 * w) / sq)
    else:
        f = 2.0 * math.acos(w) / math.sqrt(sq)
    return x * f, y * f, z * f


@njit(**_NJ)
def from_rotvec(rx, ry, rz):
    """Rotation vector -> quaternion, the exact exponential map with a Taylor form near zero."""
    hx, hy, hz = 0.5 * rx, 0.5 * ry, 0.5 * rz
    m2 = hx * hx + hy * hy + hz * hz
    if m2 * m2 < 5.328e-15:
        w = 1.0 - 0.5 * m2
        s = 1.0 - m2 / 6.0
    else:
        m = math.sqrt(m2)
        w = math.cos(m)
        s = math.sin(m) / m
    return w, s * hx, s * hy, s * hz


@njit(**_NJ)
def align_to_x(px, py, pz):
    """The rotation that turns p onto +x (FromAngleToPosX), with its small-angle shortcut.

    The shortcut tests only ratios, so p along -x gives about the identity (physics.md section 17).
    """
    if px == 0.0 and py == 0.0 and pz == 0.0:
        return 1.0, 0.0, 0.0, 0.0
    ry = py / px
    rz = pz / px
    if abs(ry) < 0.01732 and abs(rz) < 0.01732:
        qy = 0.5 * rz
        qz = -0.5 * ry
        return 1.0 - 0.5 * (qy * qy + qz * qz), 0.0, qy, qz
    n = math.sqrt(px * px + py * py + pz * pz)
    ux, uy, uz = px / n, py / n, pz / n
    # the rotation by theta = acos(ux) about (0, uz, -uy) / sin(theta) with no trigonometric call: the
    # half-way quaternion (1 + cos(theta), sin(theta) axis) = (1 + ux, 0, uz, -uy), normalised
    # (it equals 2 cos(theta/2) (cos(theta/2), sin(theta/2) axis), and stays accurate near theta = pi)
    w = 1.0 + min(1.0, max(-1.0, ux))
    if w < 5e-15:  # theta > pi - 1e-7 (1 + cos(theta) < 1 - cos(1e-7))
        return 0.0, 0.0, 1.0, 0.0
    inv = 1.0 / math.sqrt(w * w + uy * uy + uz * uz)
    return w * inv, 0.0, uz * inv, -uy * inv


@njit(**_NJ)
def to_axis_x(axis, x, y, z):
    """The link-axis permutation P that maps the link axis onto +x (X: identity, Y: -90 deg about z,
    Z: +90 deg about y)."""
    if axis == 0:
        return x, y, z
    if axis == 1:
        return y, -x, z
    return z, y, -x


@njit(**_NJ)
def to_axis_original(axis, x, y, z):
    """The inverse of to_axis_x."""
    if axis == 0:
        return x, y, z
    if axis == 1:
        return -y, x, z
    return -z, y, x
