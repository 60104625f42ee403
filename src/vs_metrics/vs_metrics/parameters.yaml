# Parameters of metrics_node. Each: type, default, unit, description, validation; refused at start-up
# when outside its rule (vs_graph.params). The halt criteria come with each episode (EpisodeInfo).
bag_dir:
  type: string
  default: bags
  description: >-
    Directory of the episode bags (one rosbag2 directory per episode, named
    <method>_<task>_<value>_<noise>_<depth>_<trial>; a rerun replaces its bag). Relative to the
    working directory. With record on, made at start-up, and refused when it cannot be made or
    written in.
record:
  type: bool
  default: true
  description: Record every episode to a bag.
status_topic:
  type: string
  default: controller/status
  description: >-
    The controller's status topic (the graph engine names its controller node "controller"; for a
    controller started as pcsh_node use pcsh_node/status).
match_timeout_s:
  type: double
  default: 1.0
  unit: s
  description: >-
    Wall time a measurement waits for its measured features (matched by stamp) once the rest of it is
    in, at a fixed rate or after the simulator stopped the episode, before it is judged on its true
    state alone and counted in missed_measurements (features of a later stamp end the wait at once);
    also how long a stopped episode waits for its last measurements. In lockstep without a stop the
    node waits as the simulator does.
  validation: {gt: 0.0, le: 60.0}
