# The recommended walker search: evosoro's bodies, palette and task (configs/evosoro_walker.yaml: 6x6x6
# CPPN bodies of four materials, 5 s runs with 1 s settling, self-collision, fitness = horizontal COM
# travel in voxel lengths), searched better. At 1,000 fresh evaluations it beat random search on all 5
# seeds, by 1.33x in the mean (median 1.22x; docs/evolution-quality.md). What it changes:
#   - AFPO on fitness and age alone: the voxel-count and muscle-count objectives of evosoro's basic.py
#     keep small, weak bodies on the Pareto front and take half its places;
#   - output activations stay evosoro's sigmoid (mutation.output_functions: false): with evosoro's rule
#     a function mutation turns an output one-signed (abs, square, ...), and then every cell has the
#     same answer: 84 % of its random bodies fill the whole lattice and 86 % have one muscle type.
# Compare with random search at the same budget:
#   voxevo bench search configs/evosoro_walker.yaml --methods random,configs/walker.yaml --evaluations 1000
name: walker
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
  weight_sigma: 0.5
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
