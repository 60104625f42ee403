"""Names and QoS profiles of the node graph (docs/node-graph.md), defined once for every node.

Names are relative, so a namespace or a remapping moves them; ``~/x`` is private to a node.
"""

from __future__ import annotations

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

# --- topics ---------------------------------------------------------------------------------------
EPISODE = "episode"
FEATURES = "features"
FEATURES_TRUE = "features_true"
GOAL_FEATURES = "goal_features"
CAMERA_INFO = "camera_info"
CAMERA_POSE = "camera_pose"
CMD_TWIST = "cmd_twist"
STATUS = "~/status"
EPISODE_RESULT = "episode_result"
EPISODE_PROGRESS = "episode_progress"
CLOCK = "/clock"

# --- services -------------------------------------------------------------------------------------
START_EPISODE = "start_episode"
STOP_EPISODE = "stop_episode"
ABORT_EPISODE = "abort_episode"

# --- frames ---------------------------------------------------------------------------------------
CAMERA_FRAME = "camera_optical_frame"
GOAL_FRAME = "goal"

# --- QoS ------------------------------------------------------------------------------------------
STREAM_DEPTH = 10
"""Keep-last depth of the streams. In lockstep at most two measurements are in flight at a time,
so no reliable stream ever drops a sample; at a fixed rate it bounds the backlog of a slow reader."""

RESULT_DEPTH = 10
"""Episode results kept for late joiners (an orchestrator that reconnects sees the last ones)."""

STREAM = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=STREAM_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""Measurements, twists, progress, /clock: reliable, volatile (the lockstep loop)."""

LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
"""Goal features, camera info, episode info: the latest value, delivered to late joiners (as tf2's
static broadcaster)."""

STATUS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=STREAM_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
"""Controller status: a stream that a late joiner also sees the latest entries of (readiness)."""

COMMANDS = STATUS_QOS
"""Controller twists: reliable and transient local, keep last 10. The simulator (and moveit_servo)
subscribe volatile and get only new twists; the metrics node subscribes transient local (parameter
twist_durability), so a subscription matched late (a controller started just before an episode) still
gets the twists published before the match: a volatile one stalled such an episode, waiting for a
twist it never got."""

RESULTS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=RESULT_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
"""Episode results."""

SENSOR = qos_profile_sensor_data
"""Best effort, keep last 5: matches any publisher (the default input of a controller fed by a camera)."""

INPUT_QOS = {"sensor_data": SENSOR, "reliable": STREAM}
"""Feature-input QoS of a controller by name (parameter ``input_qos``)."""
