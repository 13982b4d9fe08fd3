"""Writes the paper's three demo scenes (YAML and VXA) into scenes/: python scenes/make_demos.py."""

import math
from pathlib import Path

import numpy as np

from engine import DOF_ALL, STANDARD_GRAVITY, Actuation, BoundaryCondition, Material, Scene, write_vxa
from engine.scenefile import write_scene_file

HERE = Path(__file__).resolve().parent
S = 0.01  # m, voxel size of every demo
FRICTION = {"mu_static": 0.5, "mu_kinetic": 0.3, "zeta_collision": 0.5}

# Resonant kick: the beam is 12 voxels along x (voxel 0 clamped), 2 wide in y (the bimorph), 1 high.
BEAM_E, BEAM_LEN, BEAM_WIDTH, CTE = 1e7, 12, 2, 0.002
BALL_R, PIN_H, PIN_GAP = 2, 6, 8  # ball radius, pin height, ball-pin gap (voxels)


def sphere_mask(shape, centre, radius):
    idx = np.indices(shape).transpose(1, 2, 3, 0)
    return np.linalg.norm(idx - np.asarray(centre, float), axis=-1) <= radius + 1e-9


def cantilever_first_mode(e, density, length, width):
    """Euler-Bernoulli f1 = (1.8751^2 / 2 pi) sqrt(E I / (rho A L^4)), I / A = w^2 / 12 (Hz)."""
    return 1.8751**2 / (2 * math.pi) * math.sqrt(e * width**2 / 12 / (density * length**4))


def beam_period():
    """The actuation period: one over the beam's first bending mode (free length from the clamp's centre)."""
    return 1.0 / cantilever_first_mode(BEAM_E, 1e3, (BEAM_LEN - 0.5) * S, BEAM_WIDTH * S)


def resonant_kick(period=None):
    """A bimorph beam swung at its first mode kicks a 10x softer ball into a 10x softer pin."""
    ball_c = (BEAM_LEN - 1 - BALL_R, BEAM_WIDTH + 1 + BALL_R, BALL_R)
    pin_y = ball_c[1] + BALL_R + PIN_GAP + 1
    nx, ny, nz = BEAM_LEN + 1, pin_y + 2, PIN_H
    grid = np.zeros((nx, ny, nz), int)
    grid[:BEAM_LEN, 0, BALL_R] = 1  # CTE +, y = 0 side of the bimorph
    grid[:BEAM_LEN, 1, BALL_R] = 2  # CTE -
    grid[sphere_mask(grid.shape, ball_c, BALL_R + 0.3)] = 3
    grid[ball_c[0] - 1:ball_c[0] + 1, pin_y:pin_y + 2, :PIN_H] = 4
    beam = dict(youngs_modulus=BEAM_E, **FRICTION)
    mats = [Material("beam_plus", cte=CTE, color=(0.8, 0.2, 0.2, 1), **beam),
            Material("beam_minus", cte=-CTE, color=(0.2, 0.2, 0.8, 1), **beam),
            Material("ball", youngs_modulus=BEAM_E / 10, color=(0.9, 0.7, 0.1, 1), **FRICTION),
            Material("pin", youngs_modulus=BEAM_E / 100, color=(0.3, 0.8, 0.3, 1), **FRICTION)]
    clamp = BoundaryCondition(where=[(0, 0, BALL_R), (0, 1, BALL_R)], fixed=DOF_ALL)
    act = Actuation(amplitude=10.0, period=period or beam_period())
    return Scene(grid, mats, voxel_size=S, gravity=STANDARD_GRAVITY, floor=True, collisions=True,
                 actuation=act, boundary_conditions=[clamp], stop_time=1.0, name="resonant_kick")


def sheet_over_sphere(n=30, radius=5, gap=1):
    """The cloth demo: an n x n x 1 sheet of 100 kPa released above a fixed sphere of voxels."""
    top = 2 * radius
    shape = (n, n, top + gap + 2)
    ball = sphere_mask(shape, ((n - 1) / 2, (n - 1) / 2, radius), radius)
    grid = np.where(ball, 2, 0)
    grid[:, :, top + gap + 1] = 1
    mats = [Material("sheet", youngs_modulus=1e5, color=(0.9, 0.3, 0.2, 1)),
            Material("sphere", youngs_modulus=1e5, color=(0.3, 0.3, 0.8, 1))]
    fix = BoundaryCondition(where=ball, fixed=DOF_ALL)
    return Scene(grid, mats, voxel_size=S, gravity=STANDARD_GRAVITY, collisions=True,
                 boundary_conditions=[fix], stop_time=0.5, name="sheet_over_sphere")


def quadruped(period=0.2, cte=0.02):
    """A 6x4 torso on four 1x1x2 legs; diagonal leg pairs expand and contract in counter-phase."""
    grid = np.zeros((6, 4, 3), int)
    grid[:, :, 2] = 1
    for x, y, k in ((0, 0, 2), (5, 3, 2), (0, 3, 3), (5, 0, 3)):
        grid[x, y, :2] = k
    phase = np.zeros(grid.shape)
    phase[5, :, :2] = 0.25  # front legs lead the back ones by a quarter period
    mats = [Material("torso", color=(0.6, 0.6, 0.6, 1), **FRICTION),
            Material("leg_plus", cte=cte, color=(0.9, 0.2, 0.2, 1), **FRICTION),
            Material("leg_minus", cte=-cte, color=(0.2, 0.3, 0.9, 1), **FRICTION)]
    return Scene(grid, mats, voxel_size=S, gravity=STANDARD_GRAVITY, floor=True,
                 actuation=Actuation(amplitude=10.0, period=period), phase_offset=phase,
                 stop_time=2.0, name="quadruped")


VXA = ("resonant_kick", "quadruped")  # the sphere's fixed voxels would be 500 VXA regions
DEMOS = {"resonant_kick": resonant_kick, "sheet_over_sphere": sheet_over_sphere, "quadruped": quadruped}


def main():
    for name, build in DEMOS.items():
        scene = build()
        write_scene_file(scene, HERE / f"{name}.yaml")
        if name in VXA:
            write_vxa(scene, HERE / f"{name}.vxa")
        print(f"{name}: {scene.n_voxels} voxels -> scenes/{name}.yaml" + (", .vxa" if name in VXA else ""))


if __name__ == "__main__":
    main()
