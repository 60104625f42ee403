# The metrics node's verdict on one measurement, published after it applied the halt criteria to it.
# In lockstep with wait_for_metrics the simulator waits for it before the next control step, so an
# episode never runs past its halt. Also the simulator's notice on episode_stopped that stop_episode (or
# a new start_episode) ended the episode after measurement `iteration` (halt_reason "stopped").

# frame_id: empty; stamp: stamp of the measurement.
std_msgs/Header header

# Episode and measurement index (FeaturePoints.episode, .iteration).
uint32 episode
uint32 iteration
# "running", or the halt reason (a label of vs_core.halt.Halt) when the episode halts at this
# measurement [-].
string halt_reason
# Mean over points of the measured pixel error at this measurement [px].
float64 error_px
