# Parameters of camera_node (vs_sim): a simulated finite camera looking at the printed target marker.
# Each: type, default, unit, description, validation. The node declares them read-only and refuses a
# value outside its rule at start-up (vs_graph.params).
width:
  type: int
  default: 1024
  unit: px
  description: Sensor width.
  validation: {ge: 16, le: 8192}
height:
  type: int
  default: 1024
  unit: px
  description: Sensor height.
  validation: {ge: 16, le: 8192}
focal_px:
  type: double
  default: 780.0
  unit: px
  description: >-
    Focal length fx = fy (square pixels). Equal to the simulator's focal length for the image loop,
    so that features from images and the simulator's goal features share one pixel scale.
  validation: {ge: 10.0, le: 1000000.0}
principal_point:
  type: double_array
  default: []
  unit: px
  description: >-
    Principal point (cx, cy) in image coordinates (pixel centres at integers). Empty: the image
    centre ((width - 1) / 2, (height - 1) / 2).
  validation: {size: [0, 2], ge: -100000.0, le: 100000.0}
distortion_model:
  type: string
  default: plumb_bob
  description: >-
    Lens distortion model, as sensor_msgs/CameraInfo names it: plumb_bob (k1, k2, p1, p2, k3),
    rational_polynomial (k1, k2, p1, p2, k3, k4, k5, k6) or equidistant (OpenCV's fisheye k1..k4).
    The image is rendered through that lens; camera_info carries the model and D.
  validation: {one_of: [plumb_bob, rational_polynomial, equidistant]}
distortion_coefficients:
  type: double_array
  default: []
  description: >-
    D of the distortion model, in OpenCV's order (5, 8 or 4 values). Empty or zero: no distortion
    (camera_info then has D = zeros). Refused when the lens model folds over the sensor.
  unit: '1'
  validation: {size: [0, 4, 5, 8], ge: -10000.0, le: 10000.0}
camera_info_qos:
  type: string
  default: latched
  description: >-
    How camera_info is published: latched (once, reliable, transient local, depth 1: the node-graph
    contract) or sensor_data (best effort, volatile, with every image and its stamp, as many camera
    drivers do).
  validation: {one_of: [latched, sensor_data]}
frame_id:
  type: string
  default: camera_optical_frame
  description: frame_id of the published image and camera_info (the camera optical frame).
target_size_m:
  type: double
  default: 0.1
  unit: m
  description: Side of the target square, printed as the marker's outer black square.
  validation: {ge: 0.001, le: 100.0}
goal_depth_m:
  type: double
  default: 1.4
  unit: m
  description: Depth of the target at the goal (vs_core.scene.Scene; the world is the goal camera frame).
  validation: {ge: 0.01, le: 1000.0}
marker_dictionary:
  type: string
  default: DICT_APRILTAG_36h11
  description: OpenCV predefined dictionary of the printed marker (cv2.aruco.generateImageMarker).
  validation:
    one_of: [DICT_APRILTAG_36h11, DICT_APRILTAG_36h10, DICT_APRILTAG_25h9, DICT_APRILTAG_16h5,
             DICT_4X4_50, DICT_5X5_50, DICT_6X6_50, DICT_7X7_50, DICT_ARUCO_ORIGINAL]
marker_id:
  type: int
  default: 0
  description: Id of the printed marker in the dictionary (below the dictionary's size).
  validation: {ge: 0, le: 2319}
quiet_zone_cells:
  type: int
  default: 1
  unit: cells
  description: White margin of the printed sheet around the marker's black border.
  validation: {ge: 1, le: 20}
black_level:
  type: double
  default: 25.0
  unit: grey level
  description: Grey level of the print's black.
  validation: {ge: 0.0, le: 255.0}
white_level:
  type: double
  default: 230.0
  unit: grey level
  description: Grey level of the paper (brighter than black_level).
  validation: {ge: 0.0, le: 255.0}
background_level:
  type: double
  default: 110.0
  unit: grey level
  description: Grey level of everything around the sheet.
  validation: {ge: 0.0, le: 255.0}
blur_sigma_px:
  type: double
  default: 0.0
  unit: px
  description: Standard deviation of a Gaussian blur of the optics; 0 for none.
  validation: {ge: 0.0, le: 20.0}
noise_sigma:
  type: double
  default: 0.0
  unit: grey level
  description: >-
    Standard deviation of additive Gaussian pixel noise; 0 for none. Its stream is a pure function of
    (the episode's seed from EpisodeInfo, or noise_seed before any episode; the frame's iteration).
  validation: {ge: 0.0, le: 100.0}
noise_seed:
  type: int
  default: 0
  description: Seed of the pixel noise for frames outside an announced episode.
  validation: {ge: 0, le: 9223372036854775807}
supersampling:
  type: int
  default: 6
  unit: samples per pixel per axis
  description: >-
    Antialiasing: n x n point samples per pixel, in a pattern where all have distinct x and y (an
    edge along the pixel grid is placed to 1 / (2 n^2) px).
  validation: {ge: 1, le: 16}
encoding:
  type: string
  default: mono8
  description: Encoding of the published image (bgr8 repeats the grey level in the three channels).
  validation: {one_of: [mono8, bgr8]}
