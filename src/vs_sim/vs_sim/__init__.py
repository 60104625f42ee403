"""ROS 2 simulation nodes: camera/scene simulator and clock."""
