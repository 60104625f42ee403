"""The marker detector node: sensor_msgs/Image + CameraInfo in, FeaturePoints out.

Every image is converted once (``vs_graph.image_conversion``), searched for the target marker
(``detect.MarkerDetector``) and, when all four corners are certain, published as the feature-point
message the controllers take: header = the image's header (stamp and frame), the corners in the
target's fixed order, undistorted into the rectified image of camera_info's K (its distortion_model
and D: plumb_bob, rational_polynomial, equidistant; ``vs_core.lens``), in the pixel convention of
parameter ``coordinates`` (default: relative to the principal point of K, square pixels of focal
length fx, as the simulator's features), and each corner's depth from the marker's pose (known
size). Episode and iteration come from the image stamp and the simulator's EpisodeInfo
(``vs_graph.episode_index``). A camera_info that cannot be used (another distortion model, a
coefficient count that is not the model's, a bad K) is refused: BAD_CAMERA_INFO for every image,
no features, until a usable one comes.

Every image gets a vs_interfaces/DetectorStatus on ``~/status``. No marker, a wrong id, a marker cut
by the image border (or lost there since the last detection) or seen twice publishes no features:
downstream, a controller's stale-input watchdog stops the arm. Bad images are reported the same way;
the node keeps running whatever it gets.

Executable: detector_node.
"""

from __future__ import annotations

import time

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image
from vs_interfaces.msg import DetectorStatus, EpisodeInfo, FeaturePoints

from vs_core.lens import Distortion, Lens
from vs_core.marker import Marker
from vs_graph import contract
from vs_graph.convert import Intrinsics, fill_points, stamp_ns, to_stamp
from vs_graph.episode_index import EpisodeIndex
from vs_graph.image_conversion import ImageFormatError, image_to_mono8
from vs_graph.params import ParameterError, declare, load_spec
from vs_graph.runtime import run_node
from vs_perception.detect import DetectionStatus, DetectorConfig, MarkerDetector, corner_depths

SPECS = load_spec("vs_perception", "detector_parameters.yaml")
NODE_NAME = "detector_node"
IMAGE = "image"
CAMERA_INFO_QOS = {"latched": contract.LATCHED, "sensor_data": contract.SENSOR}
LENS_CHECK_STEP_PX = 16.0
MAX_LENS_ROUND_TRIP_PX = 1e-6
"""A camera_info whose lens model does not invert over its image to within this [px] (checked on a
grid every LENS_CHECK_STEP_PX) is refused: the model folds there."""

_CODES = {
    DetectionStatus.OK: DetectorStatus.OK,
    DetectionStatus.NO_MARKER: DetectorStatus.NO_MARKER,
    DetectionStatus.WRONG_ID: DetectorStatus.WRONG_ID,
    DetectionStatus.PARTIAL_VIEW: DetectorStatus.PARTIAL_VIEW,
    DetectionStatus.AMBIGUOUS: DetectorStatus.AMBIGUOUS,
}


class DetectorNode(Node):
    """Detects the target marker in every image. Parameters: detector_parameters.yaml."""

    def __init__(self, name: str = NODE_NAME, **node_kwargs):
        super().__init__(name, **node_kwargs)
        self.cfg = cfg = declare(self, SPECS)
        try:
            self.marker = Marker(cfg["marker_dictionary"], cfg["marker_id"])
        except ValueError as exc:
            raise ParameterError(f"parameter 'marker_id': {exc}") from None
        self.detector = MarkerDetector(self.marker, DetectorConfig(refinement=cfg["refinement"],
                                                                   border_margin_px=cfg["border_margin_px"]))
        self._camera_info: CameraInfo | None = None
        self._intrinsics: Intrinsics | None = None
        self._lens: Lens | None = None
        """K and the distortion of the camera, None without distortion."""
        self._camera_info_problem = ""
        """Why the latest camera_info was refused, empty when it is in use."""
        self._camera_info_key: tuple | None = None
        self.index = EpisodeIndex()
        """Episode and iteration of the frames, from the latest EpisodeInfo."""
        self._last_corners: np.ndarray | None = None
        self._next_log = 0.0
        self.images = 0
        """Images received."""

        self._features_pub = self.create_publisher(FeaturePoints, contract.FEATURES, contract.STREAM)
        self._status_pub = self.create_publisher(DetectorStatus, contract.STATUS, contract.STATUS_QOS)
        self.create_subscription(Image, IMAGE, self._on_image, contract.INPUT_QOS[cfg["input_qos"]])
        self.create_subscription(CameraInfo, contract.CAMERA_INFO, self._on_camera_info,
                                 CAMERA_INFO_QOS[cfg["camera_info_qos"]])
        self.create_subscription(EpisodeInfo, contract.EPISODE, self._on_episode, contract.LATCHED)
        self._publish_status(DetectorStatus.WAITING_FOR_CAMERA_INFO, None, 0, 0, message="no camera_info yet")

    # --- inputs -----------------------------------------------------------------------------------

    def _on_camera_info(self, msg: CameraInfo) -> None:
        """Take the camera's intrinsics and lens distortion, or refuse the message (no features until a
        usable one comes: never points published as undistorted that were not). A camera_info equal
        to the last one (a driver publishes it with every image) changes nothing."""
        key = (tuple(msg.k), msg.width, msg.height, msg.distortion_model, tuple(msg.d))
        if key == self._camera_info_key:
            if not self._camera_info_problem:
                self._camera_info = msg
            return
        self._camera_info_key = key
        try:
            intrinsics = Intrinsics.from_msg(msg)
            distortion = Distortion(msg.distortion_model, tuple(msg.d))
            K = np.reshape(np.asarray(msg.k, dtype=float), (3, 3))
            if not distortion.is_identity and msg.width and msg.height:
                error = distortion.round_trip_error_px(K, msg.width, msg.height, LENS_CHECK_STEP_PX)
                if not error <= MAX_LENS_ROUND_TRIP_PX:
                    raise ValueError(f"distortion {distortion.model} {list(distortion.coefficients)} is not invertible "
                                     f"over the {msg.width} x {msg.height} px image (undistort -> distort misses by "
                                     f"{error:.3g} px)")
        except ValueError as exc:
            problem = f"camera_info refused: {exc}"
            self.get_logger().error(problem)
            self._publish_status(DetectorStatus.BAD_CAMERA_INFO, msg.header, self.index.episode, 0, message=problem)
            self._camera_info_problem, self._camera_info, self._intrinsics, self._lens = problem, None, None, None
            return
        self._camera_info, self._intrinsics, self._camera_info_problem = msg, intrinsics, ""
        self._lens = None if distortion.is_identity else Lens(K, distortion)
        lens = "no distortion" if self._lens is None else f"{distortion.model} distortion, undistorted with K"
        self._publish_status(DetectorStatus.WAITING_FOR_IMAGES, None, self.index.episode, 0,
                             message=f"ready: camera_info {msg.width} x {msg.height} px received ({lens})")

    def _on_episode(self, msg: EpisodeInfo) -> None:
        self.index.start(msg.episode, stamp_ns(msg.header.stamp), msg.rate_hz, msg.lockstep, msg.seed)
        self._last_corners = None

    def _on_image(self, msg: Image) -> None:
        start = time.perf_counter()
        self.images += 1
        index = self.index.index(stamp_ns(msg.header.stamp))
        if index is None:
            self._reject(DetectorStatus.STALE_IMAGE, msg, self.index.episode, 0, start,
                         "image stamped before the current episode's first measurement")
            return
        episode, iteration = index
        if self._camera_info_problem:
            self._reject(DetectorStatus.BAD_CAMERA_INFO, msg, episode, iteration, start, self._camera_info_problem)
            return
        if self._intrinsics is None:
            self._publish_status(DetectorStatus.WAITING_FOR_CAMERA_INFO, msg.header, episode, iteration,
                                 start=start, message="no camera_info yet: image dropped")
            return
        try:
            grey = image_to_mono8(msg)
        except ImageFormatError as exc:
            self._reject(DetectorStatus.BAD_IMAGE, msg, episode, iteration, start, str(exc))
            return
        info = self._camera_info
        if (info.width or info.height) and (info.width, info.height) != (msg.width, msg.height):
            self._reject(DetectorStatus.BAD_IMAGE, msg, episode, iteration, start,
                         f"image is {msg.width} x {msg.height} px, camera_info says {info.width} x {info.height}")
            return
        detection = self.detector.detect(grey, self._lens)
        if not detection.ok:
            code, text = _CODES[detection.status], detection.message
            if detection.status == DetectionStatus.NO_MARKER and self._lost_at_border(grey.shape):
                code, text = DetectorStatus.PARTIAL_VIEW, "marker lost at the image border since the last detection"
            self._reject(code, msg, episode, iteration, start, text, detection.ids)
            return
        self._last_corners = detection.image_corners
        message = ""
        depth = None
        if self.cfg["estimate_depth"]:
            depth = corner_depths(detection.corners, np.reshape(info.k, (3, 3)), self.cfg["marker_size_m"])
            if depth is None:
                message = "no marker pose: depth left empty"
        if self.cfg["coordinates"] == "principal_point":
            f = self._intrinsics.to_core(detection.corners[:, 0], detection.corners[:, 1])
        else:
            f = detection.corners
        out = FeaturePoints(episode=episode, iteration=iteration)
        out.header = msg.header
        fill_points(out, f[:, 0], f[:, 1], depth)
        self._features_pub.publish(out)
        self._publish_status(DetectorStatus.OK, msg.header, episode, iteration, detection.ids, start, message)

    # --- outputs ----------------------------------------------------------------------------------

    def _lost_at_border(self, shape: tuple[int, int]) -> bool:
        """The last detection of the episode lay within one marker side of the image border."""
        if self._last_corners is None:
            return False
        c = self._last_corners
        side = float(np.max(np.linalg.norm(c - np.roll(c, 1, axis=0), axis=1)))
        height, width = shape
        gap = min(float(np.min(c[:, 0])), float(np.min(c[:, 1])), width - 1 - float(np.max(c[:, 0])),
                  height - 1 - float(np.max(c[:, 1])))
        return gap < side

    def _reject(self, code: int, msg: Image, episode: int, iteration: int, start: float, text: str, ids=()) -> None:
        self._log(f"image {episode}/{iteration}: {text}")
        self._publish_status(code, msg.header, episode, iteration, ids, start, text)

    def _publish_status(self, code: int, header, episode: int, iteration: int, ids=(), start: float | None = None,
                        message: str = "") -> None:
        status = DetectorStatus(code=int(code), episode=int(episode), iteration=int(iteration),
                                marker_ids=[int(i) for i in ids], message=message,
                                processing_ms=float("nan") if start is None else (time.perf_counter() - start) * 1e3)
        if header is not None:
            status.header = header
        else:
            status.header.stamp = to_stamp(max(self.get_clock().now().nanoseconds, 0))
        self._status_pub.publish(status)

    def _log(self, text: str) -> None:
        now = time.monotonic()
        if now >= self._next_log:
            self._next_log = now + self.cfg["log_throttle_s"]
            self.get_logger().warning(text)


def main(args: list[str] | None = None) -> int:
    return run_node(lambda context: DetectorNode(context=context), args, NODE_NAME)
