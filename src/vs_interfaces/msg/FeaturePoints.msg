# Image point features of one camera frame, in the camera's pixel grid.

# frame_id: camera optical frame (x right, y down, z forward); stamp: time the image was taken.
std_msgs/Header header

# Episode counter, from 0; the same for every message of one episode.
uint32 episode
# Control iteration within the episode, from 0.
uint32 iteration

# Horizontal pixel coordinate of each point, relative to the principal point, positive right [px].
float64[] u
# Vertical pixel coordinate of each point, relative to the principal point, positive down [px].
# Same length as u; point i is (u[i], v[i]).
float64[] v
# Depth Z of each point along the optical axis in the camera optical frame [m].
# Optional: empty when unknown, otherwise one value per point (same length as u).
float64[] depth
