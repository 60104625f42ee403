# Outcome of one servo episode, published once when the episode halts (docs/spec.md "Halt criteria", "Metrics").
# One results.csv row of the orchestrator is one of these.

# frame_id: empty (not a spatial quantity); stamp: stamp of the halting measurement.
std_msgs/Header header

# Episode counter, from 0.
uint32 episode
# Control method: "ibvs", "2.5d", "kd" or "pcsh" (vs_core.control.LAWS) [-].
string method
# Task: "t1" .. "t4" (vs_core.tasks.TASKS; docs/spec.md "Tasks") [-].
string task
# Task value in the task's unit: deg for t1, t3, t4; m for t2.
float64 value
# Standard deviation of the Gaussian pixel noise added to u and v of every measured point [px].
float64 noise_px
# Depth the controller used: "true", "goal" or "initial" (vs_core.scene.DEPTH_MODES) [-].
string depth_mode
# Trial index within one (method, task, value, noise_px, depth_mode) cell, from 0.
uint32 trial
# Base seed of the sweep, as in results.csv; the episode's noise stream is
# vs_core.noise.episode_seed(seed, method, task, value, noise_px, depth_mode, trial) [-].
uint64 seed
# Control steps executed until the halt (the halting measurement's index).
uint32 iterations
# Mean over points of the measured (noisy) pixel error ||f_i - f_i*|| at the halt [px].
float64 final_error_px
# The same on the noise-free features [px].
float64 final_error_true_px
# Max over measurements 0..iterations and points of ||f_i|| (noise-free), the distance from the
# principal point [px].
float64 max_feature_excursion_px
# Max over measurements of the distance of the camera centre from its GOAL position [m].
float64 max_camera_excursion_m
# Max over measurements of the angle of the rotation between the camera and its GOAL orientation
# (axis-angle magnitude, 0..180) [deg].
float64 max_camera_rotation_deg
# Why the episode stopped: a label of vs_core.halt.Halt: "success", "steady", "max_iterations",
# "diverged_retreat", "diverged_depth", "diverged_fov", "singular_jacobian", "homography_failed",
# "no_valid_decomposition" or "node_died" [-].
string halt_reason
