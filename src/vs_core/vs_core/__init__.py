"""Pure-numpy visual-servo core: no ROS imports allowed in this package."""
