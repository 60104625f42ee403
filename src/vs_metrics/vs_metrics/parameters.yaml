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
