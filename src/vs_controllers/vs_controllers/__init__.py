"""ROS 2 controller nodes wrapping the vs_core control laws."""
