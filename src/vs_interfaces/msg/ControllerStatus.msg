# State of a controller node, published on ~/status after every control step (stamp = the features'
# stamp) and whenever its waiting state changes (reliable, transient local: a late joiner sees the
# latest). Modelled on moveit_servo's StatusCode.

# Status codes: 0-9 running or finished normally, 10-19 waiting for input, 20-29 bad input,
# 30-39 internal failure. Every code but OK and DISENGAGED comes with a zero twist (WAITING_* only when
# features arrive).
# A twist was computed and published.
uint8 OK = 0
# The measured error is below the controller's success_px and motion has stopped: in mode episode the
# episode succeeded (zero twist for every further message of the episode); in mode regulate the node holds
# (zero twist) until the error rises above resume_px.
uint8 HALTED_SUCCESS = 1
# No desired features (goal) received yet.
uint8 WAITING_FOR_GOAL = 10
# No camera intrinsics received yet.
uint8 WAITING_FOR_CAMERA_INFO = 11
# Goal and intrinsics received: ready, no feature message yet (or none since the last timeout).
uint8 WAITING_FOR_FEATURES = 12
# Disengaged (parameter start_enabled, service ~/enable): no twist at all, whatever arrives; error_px is
# the measured error when the features can be judged.
uint8 DISENGAGED = 13
# The newest feature message is older than the command timeout.
uint8 STALE_INPUT = 20
# Input rejected: point count different from the goal's, mismatched array lengths, NaN or inf,
# missing depth where the depth mode needs it, points at or behind the camera (depth <= 0).
uint8 MALFORMED_INPUT = 21
# The control law failed (law_status says how), or it produced a non-finite twist.
uint8 LAW_FAILURE = 30

# frame_id: camera optical frame of the commanded twist; stamp: stamp of the features it answers
# (the node's clock time for timeout and waiting messages).
std_msgs/Header header

# One of the constants above.
uint8 code
# vs_core.control.LawStatus of the step: 0 OK, 1 singular Jacobian, 2 homography failed,
# 3 no valid decomposition; 0 when the law did not run [-].
uint8 law_status
# Control method name: "ibvs", "2.5d", "kd" or "pcsh" [-].
string method
# Episode and measurement index of the features this status answers (FeaturePoints.episode, .iteration).
uint32 episode
uint32 iteration
# Mean over points of the measured pixel error ||f_i - f_i*|| (vs_core.halt.mean_point_error) [px];
# NaN when not computed.
float64 error_px
# Human-readable detail, empty when code is OK.
string message
