# Beyond the reference: Cheney 2013's argmax decoder with per-voxel actuation phase, bred by NSGA-II
# for peak jump height against body size.
name: jumper
seed: 7
grid: {x: 5, y: 5, z: 5}
algorithm: nsga2
population: 16
generations: 20
objectives: [fitness, num_voxels]
cppn:
  hidden_activations: [sin, abs, square, sigmoid, gaussian]
decoder:
  kind: argmax
  phase_offset: true
task:
  kind: jumping
  sim_time: 2.0
  settle_time: 0.5
  record_every: 0.01
sim:
  dt_frac: 0.9
  dt_rule: safe
