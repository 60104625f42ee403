# State of a controller node, published on ~/status after every control step.

# Status codes: 0-9 running or finished normally, 10-19 waiting for input, 20-29 bad input,
# 30-39 internal failure. Every code but OK comes with a zero twist.
# A twist was computed and published.
uint8 OK = 0
# The error is below the tolerance: the episode succeeded and motion has stopped.
uint8 HALTED_SUCCESS = 1
# No desired features (goal) received yet.
uint8 WAITING_FOR_GOAL = 10
# No camera intrinsics received yet.
uint8 WAITING_FOR_CAMERA_INFO = 11
# The newest feature message is older than the command timeout.
uint8 STALE_INPUT = 20
# Input rejected: mismatched array lengths, non-finite values, wrong point count.
uint8 MALFORMED_INPUT = 21
# The control law failed, e.g. a singular interaction matrix.
uint8 LAW_FAILURE = 30

# frame_id: camera optical frame of the commanded twist; stamp: time of the control step.
std_msgs/Header header

# One of the constants above.
uint8 code
# Control method name, e.g. "ibvs", "pcsh" [-].
string method
# Episode counter, from 0.
uint32 episode
# Control iteration within the episode, from 0.
uint32 iteration
# Current image-feature error of the measured features (metric defined in vs_core) [px];
# NaN when not computed.
float64 error_px
# Human-readable detail, empty when code is OK.
string message
