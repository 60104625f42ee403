# The main job's default sweep: a small grid on every axis of the paper's.
name: quick
base_seed: 0
methods: [ibvs]
tasks:
  t1: [30, 90, 150, 170, 180]
  t2: [-1.0, -0.5, 0.5, 1.0]
  t3: [10, 30, 50]
  t4: [20, 40, 60, 80]
noise_px: [0.0, 0.4, 0.8]
depth_modes: ["true", goal, initial]
trials: 10
max_iterations: 300
