# The paper's grid (section 5, docs/spec.md): all four methods, all four tasks on their default grids,
# noise 0..0.8 px with 100 trials per noisy cell, all three depth modes (~332,000 episodes).
# `vs-orchestrate sweep --config configs/paper.yaml --out results/paper` (resumable; then the report).
name: paper
base_seed: 0
methods: [ibvs, 2.5d, kd, pcsh]
tasks:
  t1: default   # 30..210 deg every 10
  t2: default   # -1..+1 m every 0.1, without 0
  t3: default   # 10..80 deg every 5
  t4: default   # 10..80 deg every 5
noise_px: [0.0, 0.2, 0.4, 0.6, 0.8]
depth_modes: ["true", goal, initial]
trials: 100
max_iterations: 300
# Variants run on the cells of the claims that do not fully reproduce, on the episodes the claims read (every
# noise level with true depth, the other depth modes noise-free), with fewer trials: the claims read cell means.
ablations:
  interaction_goal: {interaction: goal, trials: 20}
  interaction_mean: {interaction: mean, trials: 20}
  decomposition_first: {decomposition: first, trials: 20}
  decomposition_optical_axis: {decomposition: optical_axis, trials: 20}
  target_0.3m: {scene: {target_size_m: 0.3}, trials: 20}
  uniform_gains: {gains: uniform, trials: 20}
  sensor_1024: {scene: {sensor_width_px: 1024, sensor_height_px: 1024}, trials: 20}
# The whole grid again with the camera on the UR5e (the report's "On a real arm"; the claims stay judged on the
# free camera): 17,388 episodes at 5 trials, about 2x a free episode's cost each (3,672 of the quick grid's in
# 50 s on 2 busy cores), so a few minutes on top of the paper's sweep.
  arm: {platform: arm, trials: 5}
