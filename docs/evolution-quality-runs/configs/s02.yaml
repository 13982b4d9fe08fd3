# A variant of configs/walker.yaml measured in docs/evolution-quality.md: the same search with smaller weight
# mutations (mutation.weight_sigma 0.2 instead of 0.5).
name: s02
seed: 1
grid: {x: 6, y: 6, z: 6}
algorithm: afpo
population: 15
newcomers: 1
generations: 1000
objectives: [fitness, age]
cppn:
  hidden_activations: [sin, abs, neg_abs, square, neg_square, sqrt_abs, neg_sqrt_abs]
  output_activation: sigmoid
decoder:
  kind: evosoro
  phase_offset: false
  min_fill: 0.3
  min_muscle: 0.1
mutation:
  max_attempts: 1500
  weight_sigma: 0.2
  output_functions: false
palette:
  soft: {name: Passive_Soft, youngs_modulus: 5.0e+6, poissons_ratio: 0.35, density: 1.0e+6, color: [0, 1, 1, 1]}
  stiff: {name: Passive_Hard, youngs_modulus: 5.0e+8, poissons_ratio: 0.35, density: 1.0e+6, color: [0, 0, 1, 1]}
  muscle_pos: {name: Active_+, youngs_modulus: 5.0e+6, poissons_ratio: 0.35, density: 1.0e+6, cte: 0.01, color: [1, 0, 0, 1]}
  muscle_neg: {name: Active_-, youngs_modulus: 5.0e+6, poissons_ratio: 0.35, density: 1.0e+6, cte: -0.01, color: [0, 1, 0, 1]}
task:
  kind: locomotion
  sim_time: 5.0
  settle_time: 1.0
  frequency: 4.0
  amplitude: 14.0
  voxel_size: 0.01
  gravity: 9.81
  floor: true
  collisions: true
  record_every: 0.05
sim:
  dt_frac: 0.9
  dt_rule: reference
fragility_threshold: 0.2
reevaluate_best: true
