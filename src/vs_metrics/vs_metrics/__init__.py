"""ROS 2 metrics node recording per-episode results."""
