# Parameters of detector_node (vs_perception). Each: type, default, unit, description, validation. The
# node declares them read-only and refuses a value outside its rule at start-up (vs_graph.params).
marker_dictionary:
  type: string
  default: DICT_APRILTAG_36h11
  description: OpenCV predefined dictionary of the target marker (cv2.aruco.getPredefinedDictionary).
  validation:
    one_of: [DICT_APRILTAG_36h11, DICT_APRILTAG_36h10, DICT_APRILTAG_25h9, DICT_APRILTAG_16h5,
             DICT_4X4_50, DICT_5X5_50, DICT_6X6_50, DICT_7X7_50, DICT_ARUCO_ORIGINAL]
marker_id:
  type: int
  default: 0
  description: >-
    Id of the target marker in the dictionary (below the dictionary's size); any other id is reported as
    WRONG_ID.
  validation: {ge: 0, le: 2319}
marker_size_m:
  type: double
  default: 0.1
  unit: m
  description: >-
    Side of the marker's outer black square (the target square), for the depth of each corner.
  validation: {gt: 0.0, le: 10.0}
estimate_depth:
  type: bool
  default: true
  description: >-
    Fill FeaturePoints.depth with each corner's depth from the marker's pose (known size, camera_info
    intrinsics), for the controllers' depth modes "true" and "initial". False: depth left empty.
refinement:
  type: string
  default: edges
  description: >-
    Corner refinement: edges (cv2.cornerSubPix, then lines fitted to the four outer edges), subpix
    (cv2.cornerSubPix only), contour, apriltag or none (OpenCV's other CORNER_REFINE_* methods).
  validation: {one_of: [edges, subpix, contour, apriltag, none]}
border_margin_px:
  type: double
  default: 4.0
  unit: px
  description: >-
    A marker with a corner closer than this to the image border is a partial view: no features.
  validation: {ge: 0.0, le: 1000.0}
coordinates:
  type: string
  default: principal_point
  description: >-
    Pixel convention of the published features, both in the rectified image of camera_info's K (lens
    distortion removed): principal_point (u = x - cx, v = (y - cy) fx / fy, the simulator's and
    vs_core's, to be read with a CameraInfo of cx = cy = 0, fy = fx) or image (the rectified pixel
    coordinates x, y, to be read with this camera's camera_info, whose K they follow).
  validation: {one_of: [principal_point, image]}
input_qos:
  type: string
  default: sensor_data
  description: >-
    QoS of the image subscription: sensor_data (best effort; matches any camera driver) or reliable
    (the simulator's lockstep loop, where no frame may be lost).
  validation: {one_of: [sensor_data, reliable]}
camera_info_qos:
  type: string
  default: sensor_data
  description: >-
    QoS of the camera_info subscription: sensor_data (best effort, volatile: matches any publisher, for a
    camera driver that publishes camera_info with every frame) or latched (reliable, transient local,
    depth 1: a publisher that sends it once, as the simulator's camera_node does).
  validation: {one_of: [latched, sensor_data]}
log_throttle_s:
  type: double
  default: 1.0
  unit: s
  description: At most one log line per this period for images that gave no features.
  validation: {gt: 0.0, le: 3600.0}
