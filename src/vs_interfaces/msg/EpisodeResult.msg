# Outcome of one servo episode, published once when the episode halts.

# frame_id: empty (not a spatial quantity); stamp: time the episode halted.
std_msgs/Header header

# Episode counter, from 0.
uint32 episode
# Control method name, e.g. "ibvs", "pcsh" [-].
string method
# Task name, e.g. "rotation_z" [-].
string task
# Magnitude of the task's displacement; its unit is defined by the task (e.g. deg or m).
float64 value
# Standard deviation of the Gaussian pixel noise added to the measured features [px].
float64 noise_px
# How the controller obtained depth, e.g. "true", "desired", "estimated" [-].
string depth_mode
# Trial index within one (method, task, value, noise_px) cell, from 0.
uint32 trial
# Random seed of the episode (noise and initial pose) [-].
uint64 seed
# Number of control iterations run.
uint32 iterations
# Final image-feature error of the measured (noisy) features (metric defined in vs_core) [px].
float64 final_error_px
# Final image-feature error of the noise-free features, same metric [px].
float64 final_error_true_px
# Largest excursion of any feature point in the image during the episode (definition in vs_core),
# pixels relative to the principal point [px].
float64 max_feature_excursion_px
# Largest excursion of the camera origin during the episode (definition in vs_core),
# measured in the world frame [m].
float64 max_camera_excursion_m
# Largest rotation angle of the camera relative to its start orientation (axis-angle magnitude,
# camera optical frame) [deg].
float64 max_camera_rotation_deg
# Why the episode stopped, e.g. "converged", "max_iterations", "diverged", "features_lost" [-].
string halt_reason
