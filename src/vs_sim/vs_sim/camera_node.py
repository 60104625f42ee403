"""A simulated camera driver: camera_pose in, sensor_msgs/Image and CameraInfo of a finite sensor out.

For every camera pose (geometry_msgs/PoseStamped in the goal frame, from the simulator) the node
renders what a real camera at that pose would see of the printed target marker (``render``) and
publishes it on ``image`` with the pose's stamp and the camera's frame, as a camera driver would;
its intrinsics and lens distortion (parameters ``distortion_model``, ``distortion_coefficients``:
the image is rendered through that lens) go on ``camera_info``, once and latched, or with every
image on sensor-data QoS as many drivers publish it (``camera_info_qos``). With the detector node
this closes the loop on pixels: sim -> camera_pose -> camera_node -> image -> detector_node ->
features -> controller -> cmd_twist -> sim. Pixel noise is reproducible: a pure function of the
episode's seed (EpisodeInfo) and the frame's iteration.

Executable: camera_node.
"""

from __future__ import annotations

import cv2
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image
from vs_interfaces.msg import EpisodeInfo

from vs_core.lens import MODELS, Distortion
from vs_core.marker import Marker
from vs_core.scene import Scene
from vs_graph import contract
from vs_graph.convert import Intrinsics, pose_matrix, stamp_ns
from vs_graph.episode_index import EpisodeIndex
from vs_graph.image_conversion import array_to_image
from vs_graph.params import ParameterError, declare, load_spec
from vs_graph.runtime import run_node
from vs_sim.render import Appearance, MarkerRenderer, Sensor

SPECS = load_spec("vs_sim", "camera_parameters.yaml")
NODE_NAME = "camera_node"
IMAGE = "image"
CAMERA_INFO_QOS = {"latched": contract.LATCHED, "sensor_data": contract.SENSOR}


def sensor_from(cfg: dict) -> Sensor:
    """The Sensor of camera_node parameters (principal point: the image centre unless given; lens
    distortion of the given model and coefficients, none when they are empty or zero)."""
    if cfg["principal_point"]:
        cx, cy = cfg["principal_point"]
    else:
        cx, cy = (cfg["width"] - 1) / 2.0, (cfg["height"] - 1) / 2.0
    model, coefficients = cfg["distortion_model"], tuple(cfg["distortion_coefficients"])
    if coefficients and len(coefficients) != MODELS[model]:
        raise ParameterError(f"parameter 'distortion_coefficients' = {list(coefficients)!r} is invalid: distortion "
                             f"model {model} takes {MODELS[model]} coefficients (or none)")
    return Sensor(cfg["width"], cfg["height"], cfg["focal_px"], cfg["focal_px"], float(cx), float(cy),
                  Distortion(model, coefficients))


def camera_info_of(sensor: Sensor, frame_id: str) -> CameraInfo:
    """The CameraInfo of ``sensor``: K, P = K (the rectified image of K), the distortion model and D
    (zeros of the model's length without distortion)."""
    msg = Intrinsics(sensor.fx, sensor.fy, sensor.cx, sensor.cy).to_msg(frame_id, sensor.width, sensor.height)
    d = sensor.distortion
    msg.distortion_model = d.model
    msg.d = list(d.coefficients) if d.coefficients else [0.0] * MODELS[d.model]
    return msg


def renderer_from(cfg: dict) -> MarkerRenderer:
    """The renderer of camera_node parameters (ParameterError when inconsistent)."""
    try:
        marker = Marker(cfg["marker_dictionary"], cfg["marker_id"], cfg["quiet_zone_cells"])
    except ValueError as exc:
        raise ParameterError(f"parameter 'marker_id': {exc}") from None
    if not cfg["white_level"] > cfg["black_level"]:
        raise ParameterError(f"parameter 'white_level' = {cfg['white_level']!r} is invalid: must be > black_level "
                             f"({cfg['black_level']!r})")
    appearance = Appearance(cfg["black_level"], cfg["white_level"], cfg["background_level"], cfg["blur_sigma_px"],
                            cfg["noise_sigma"], cfg["supersampling"])
    scene = Scene(target_size_m=cfg["target_size_m"], goal_depth_m=cfg["goal_depth_m"])
    try:
        return MarkerRenderer(sensor_from(cfg), marker, scene, appearance)
    except ValueError as exc:
        if isinstance(exc, ParameterError):
            raise
        raise ParameterError(f"parameter 'distortion_coefficients': {exc}") from None


class CameraNode(Node):
    """Renders one image per camera pose. Parameters: camera_parameters.yaml."""

    def __init__(self, name: str = NODE_NAME, **node_kwargs):
        super().__init__(name, **node_kwargs)
        self.cfg = cfg = declare(self, SPECS)
        self.renderer = renderer_from(cfg)
        s = self.renderer.sensor
        self.index = EpisodeIndex()
        """Episode, iteration and noise seed of the frames, from the latest EpisodeInfo."""
        self.frames = 0
        """Images published."""

        self._image_pub = self.create_publisher(Image, IMAGE, contract.STREAM)
        self._info_pub = self.create_publisher(CameraInfo, contract.CAMERA_INFO, CAMERA_INFO_QOS[cfg["camera_info_qos"]])
        self._info_with_images = cfg["camera_info_qos"] == "sensor_data"
        self.camera_info = camera_info_of(s, cfg["frame_id"])
        if not self._info_with_images:
            self._info_pub.publish(self.camera_info)
        self.create_subscription(PoseStamped, contract.CAMERA_POSE, self._on_pose, contract.STREAM)
        self.create_subscription(EpisodeInfo, contract.EPISODE, self._on_episode, contract.LATCHED)

    def _on_episode(self, msg: EpisodeInfo) -> None:
        self.index.start(msg.episode, stamp_ns(msg.header.stamp), msg.rate_hz, msg.lockstep, msg.seed)

    def _on_pose(self, msg: PoseStamped) -> None:
        """Render the frame of this pose and publish it at once (the pose is the shutter)."""
        try:
            T_wc = pose_matrix(msg)
        except ValueError as exc:
            self.get_logger().warning(f"camera_pose ignored: {exc}")
            return
        index = self.index.index(stamp_ns(msg.header.stamp))
        iteration = 0 if index is None else index[1]
        seed = self.cfg["noise_seed"] if self.index.seed is None else self.index.seed
        grey = self.renderer.render(T_wc, seed=seed, iteration=iteration)
        if self.cfg["encoding"] == "bgr8":
            out = array_to_image(cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR), "bgr8")
        else:
            out = array_to_image(grey, "mono8")
        out.header.stamp = msg.header.stamp
        out.header.frame_id = self.cfg["frame_id"]
        if self._info_with_images:  # stamped as its image, before it
            self.camera_info.header = out.header
            self._info_pub.publish(self.camera_info)
        self._image_pub.publish(out)
        self.frames += 1


def main(args: list[str] | None = None) -> int:
    return run_node(lambda context: CameraNode(context=context), args, NODE_NAME)

