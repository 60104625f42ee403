# Image point features of one camera frame, in the pixel grid of the camera that camera_info describes.
# A real detector publishes raw image coordinates; controllers and the metrics node convert them to the
# core's square-pixel coordinates with the camera's intrinsics (fx, fy, cx, cy of sensor_msgs/CameraInfo):
#   u_core = x - cx,  v_core = (y - cy) * fx / fy   [px of focal length fx, relative to the principal point]
# The simulator's CameraInfo has cx = cy = 0 and fx = fy, so its x, y are already core coordinates.

# frame_id: camera optical frame (x right, y down, z forward); stamp: time the image was taken
# (in lockstep, the simulation time of the measurement; twists answering it carry the same stamp).
std_msgs/Header header

# Episode counter, from 0; the same for every message of one episode (a change resets the controller).
uint32 episode
# Measurement index within the episode: k = number of control steps executed before it, from 0.
uint32 iteration

# Horizontal image coordinate x of each point, positive right [px].
float64[] u
# Vertical image coordinate y of each point, positive down [px]. Same length as u; point i is (u[i], v[i]).
# Points keep a fixed order (correspondences with the goal features are known).
float64[] v
# Depth Z of each point along the optical axis of the camera optical frame [m], > 0 in front of the camera.
# Optional: empty when unknown, otherwise one value per point (same length as u). Required by the
# controllers' depth mode "true" and "initial".
float64[] depth
