"""Camera images to feature points: the marker detector (OpenCV ArUco/AprilTag) and its node."""
