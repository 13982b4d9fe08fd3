version: 1
name: quadruped
voxel_size: 0.01
materials:
  torso:
    mu_static: 0.5
    mu_kinetic: 0.3
    zeta_collision: 0.5
    color: [0.6, 0.6, 0.6, 1]
  leg_plus:
    cte: 0.02
    mu_static: 0.5
    mu_kinetic: 0.3
    zeta_collision: 0.5
    color: [0.9, 0.2, 0.2, 1]
  leg_minus:
    cte: -0.02
    mu_static: 0.5
    mu_kinetic: 0.3
    zeta_collision: 0.5
    color: [0.2, 0.3, 0.9, 1]
grid:
  layers:
  - ['200003', '000000', '000000', '300002']
  - ['200003', '000000', '000000', '300002']
  - ['111111', '111111', '111111', '111111']
environment: {gravity: 9.80665, floor: true, collisions: false}
actuation: {amplitude: 10.0, period: 0.2, base: 0.0, start_time: 0.0, contraction_only: false}
phase_offset:
- - [0.0, 0.0, 0.0, 0.0, 0.0, 0.25]
  - [0.0, 0.0, 0.0, 0.0, 0.0, 0.25]
  - [0.0, 0.0, 0.0, 0.0, 0.0, 0.25]
  - [0.0, 0.0, 0.0, 0.0, 0.0, 0.25]
- - [0.0, 0.0, 0.0, 0.0, 0.0, 0.25]
  - [0.0, 0.0, 0.0, 0.0, 0.0, 0.25]
  - [0.0, 0.0, 0.0, 0.0, 0.0, 0.25]
  - [0.0, 0.0, 0.0, 0.0, 0.0, 0.25]
- - [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
boundary_conditions: []
simulation: {stop_time: 2.0, stop_steps: null, dt_frac: 1.0, dt_rule: safe}
