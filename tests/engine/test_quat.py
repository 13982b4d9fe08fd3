"""The quaternion helpers against their definitions (physics.md section 0): numbers nobody chose."""

import math

import numpy as np

from engine.quat import align_to_x, from_rotvec, qmul, qrot, to_rotvec


def _outside_shortcut(p):
    return not (abs(p[1] / p[0]) < 0.01732 and abs(p[2] / p[0]) < 0.01732)


def test_align_to_x_turns_p_onto_plus_x_with_a_unit_quaternion():
    """Outside Voxelyze's small-ratio shortcut, align_to_x(p) rotates p onto +|p| x, about an axis
    perpendicular to x, by the angle between p and x; near-antiparallel p included."""
    rng = np.random.default_rng(7)
    cases = rng.normal(size=(3000, 3))
    cases[:1000, 0] = -np.abs(cases[:1000, 0]) * 30.0  # within a few degrees of -x
    checked = 0
    for p in cases:
        if not _outside_shortcut(p):
            continue
        w, x, y, z = align_to_x(*p)
        n = float(np.linalg.norm(p))
        r = qrot(w, x, y, z, *p)
        assert abs(w * w + x * x + y * y + z * z - 1.0) < 1e-14
        assert x == 0.0  # the axis is perpendicular to x
        np.testing.assert_allclose(r, (n, 0.0, 0.0), rtol=0, atol=1e-13 * n)
        assert math.isclose(2.0 * math.acos(min(1.0, w)), math.acos(p[0] / n), rel_tol=0, abs_tol=1e-7)
        checked += 1
    assert checked > 2000


def test_align_to_x_antiparallel_limit_turns_half_a_turn_about_y():
    assert align_to_x(-1.0, 0.0, 0.0)[0] == 1.0  # Voxelyze's shortcut: -x reads as the identity
    w, x, y, z = align_to_x(-1.0, 1e-9, 1e-1)
    assert abs(qrot(w, x, y, z, -1.0, 1e-9, 1e-1)[0] - math.sqrt(1.0 + 1e-18 + 1e-2)) < 1e-14


def test_rotvec_round_trip_and_composition():
    """Exact above Voxelyze's small-angle form of to_rotvec (sin^2(angle/2) < 2.4e-3, about 5.6 deg),
    which is kept as theirs."""
    rng = np.random.default_rng(3)
    dirs = rng.normal(size=(200, 3))
    for v in dirs / np.linalg.norm(dirs, axis=1)[:, None] * rng.uniform(0.2, 1.5, (200, 1)):
        q = from_rotvec(*v)
        np.testing.assert_allclose(to_rotvec(*q), v, rtol=0, atol=1e-12)
        # rotating by q then by q again equals rotating by 2v
        qq = qmul(*q, *q)
        np.testing.assert_allclose(qq, from_rotvec(*(2 * v)), rtol=0, atol=1e-12)
