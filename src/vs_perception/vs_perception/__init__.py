"""Camera images to feature points: the fiducial marker, its detector, the Image <-> numpy codec."""
