# Parameters of the controller nodes (ibvs_node, vs25d_node, kd_node, pcsh_node; one implementation).
# Each: type, default, unit, description, validation. The node declares them read-only and refuses a
# value outside its rule at start-up, naming the parameter and the allowed range (vs_graph.params).
control_rate_hz:
  type: double
  default: 30.0
  unit: Hz
  description: >-
    Rate of the feature stream, i.e. of the control steps. A law's per-iteration twist times this rate
    is the published twist in m/s and rad/s; the simulator integrates over 1 / rate.
  validation: {gt: 0.0, le: 1000.0}
gains:
  type: double_array
  default: []
  unit: 1/iteration
  description: >-
    Diagonal of the gain matrix Gamma in the order Tx, Ty, Tz, wx, wy, wz, per control iteration
    (the paper's units). Empty: the method's calibrated gains from gains_file. Beyond 2 per iteration the
    loop diverges even with an exact interaction matrix (each step overshoots the goal by more than the error).
  validation: {size: [0, 6], ge: 0.0, le: 2.0}
gains_file:
  type: string
  default: ""
  description: Gains table (vs_core/data/gains.yaml layout); empty for the committed calibration.
interaction:
  type: string
  default: current
  description: >-
    Where Jacobian-based laws evaluate the interaction matrix: at the current features, at the goal
    (goal features and goal depth) or the mean of the two (ViSP's CURRENT, DESIRED, MEAN).
  validation: {one_of: [current, goal, mean]}
depth_mode:
  type: string
  default: "true"
  description: >-
    Depth the law uses: "true" (the depth field of each feature message, required), "goal"
    (goal_depth_m for every point) or "initial" (each point's depth in the episode's first message).
  validation: {one_of: ["true", goal, initial]}
goal_depth_m:
  type: double
  default: 1.4
  unit: m
  description: >-
    Depth of the target at the goal, for depth mode "goal" and for goal features that carry no depth.
  validation: {ge: 0.01, le: 1000.0}
goal_u:
  type: double_array
  default: []
  unit: px
  description: >-
    Goal features from the parameter file instead of the goal_features topic: image x of each point
    (same convention as FeaturePoints). Empty: take the goal from the latched goal_features topic.
  validation: {ge: -100000.0, le: 100000.0}
goal_v:
  type: double_array
  default: []
  unit: px
  description: Image y of each goal point (with goal_u; same length).
  validation: {ge: -100000.0, le: 100000.0}
goal_depth:
  type: double_array
  default: []
  unit: m
  description: Depth of each goal point (with goal_u); empty for goal_depth_m at every point.
  validation: {gt: 0.0, le: 100.0}
max_linear_speed:
  type: double
  default: 0.5
  unit: m/s
  description: >-
    Saturation of the linear velocity. A twist beyond either limit is scaled down as a whole, so its
    direction is kept. .inf disables the limit.
  validation: {gt: 0.0, finite: false}
max_angular_speed:
  type: double
  default: 1.0
  unit: rad/s
  description: Saturation of the angular velocity (see max_linear_speed). .inf disables the limit.
  validation: {gt: 0.0, finite: false}
command_timeout_s:
  type: double
  default: 0.25
  unit: s
  description: >-
    Features older than this (their stamp against the node's clock, or no new message for this long)
    are stale: the node publishes one zero twist and a STALE_INPUT status and keeps waiting.
  validation: {gt: 0.0, le: 60.0}
success_px:
  type: double
  default: 1.0
  unit: px
  description: >-
    Halt: when the mean measured point error falls below this, the node publishes a zero twist and
    HALTED_SUCCESS for the rest of the episode (docs/spec.md success criterion). 0 disables the halt.
  validation: {ge: 0.0, le: 1000.0}
output_frame:
  type: string
  default: camera_optical_frame
  description: frame_id of the published twist (the camera optical frame whose features are servoed).
twist_stamped:
  type: bool
  default: true
  description: Publish geometry_msgs/TwistStamped on cmd_twist (true) or plain geometry_msgs/Twist (false).
input_qos:
  type: string
  default: sensor_data
  description: >-
    QoS of the features subscription: sensor_data (best effort; matches any publisher, for cameras)
    or reliable (the simulator's lockstep loop).
  validation: {one_of: [sensor_data, reliable]}
log_throttle_s:
  type: double
  default: 1.0
  unit: s
  description: At most one log line per this period for rejected (malformed or stale) input.
  validation: {gt: 0.0, le: 3600.0}
