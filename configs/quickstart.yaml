# A small walker run: about two minutes on 2 cores (5x5x5, 10 + 1 per generation, 2.5 s runs).
#   voxevo evolve configs/quickstart.yaml --out runs/quickstart.sqlite   (or: voxevo up configs/quickstart.yaml)
name: quickstart
seed: 1
grid: {x: 5, y: 5, z: 5}
algorithm: afpo
population: 10
newcomers: 1
generations: 16
objectives: [fitness, age]
decoder:
  kind: evosoro
  min_fill: 0.3
  min_muscle: 0.1
task:
  kind: locomotion
  sim_time: 2.5        # s, including settling
  settle_time: 0.5
  frequency: 4.0       # Hz
  amplitude: 14.0      # degC; CTE +-0.01 gives +-14 % muscle size change
  voxel_size: 0.01
  record_every: 0.05
sim:
  dt_frac: 0.9
  dt_rule: safe
fragility_threshold: 0.2
reevaluate_best: true
workers: 2
