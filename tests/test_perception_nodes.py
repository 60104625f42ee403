"""The camera and detector nodes in-process: a private rclpy Context per test, executors stepped with
spin_once, fixed stamps. What the detector publishes for good and bad images, what the camera
publishes for a pose, and the two chained (pose -> image -> features)."""

import dataclasses
import time

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, Image
from vs_interfaces.msg import DetectorStatus, EpisodeInfo, FeaturePoints

from vs_core import tasks
from vs_core.camera import project
from vs_core.geometry import make_pose
from vs_core.marker import Marker
from vs_core.scene import Scene, camera_points
from vs_graph import contract
from vs_graph.convert import fill_pose, stamp_ns, to_stamp
from vs_graph.image_conversion import array_to_image, image_to_array
from vs_graph.params import ParameterError
from vs_perception.detect import DetectionStatus
from vs_perception.detector_node import DetectorNode
from vs_sim.camera_node import CameraNode, camera_info_of
from vs_sim.render import Appearance, MarkerRenderer, Sensor
from test_perception import LENSES, NOISY, distorted_corner_errors

pytestmark = pytest.mark.node

SCENE = Scene()
RENDERER = MarkerRenderer()
SENSOR = RENDERER.sensor
RATE_HZ = 30.0
PERIOD_NS = int(round(1e9 / RATE_HZ))
T0_NS = 10 * 1_000_000_000
FRAME = "camera_optical_frame"
TIMEOUT_S = 10.0


@pytest.fixture
def ros(ros_domain_id):
    context = Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    nodes = []
    yield context, executor, nodes
    executor.shutdown()
    for node in nodes:
        node.destroy_node()
    rclpy.shutdown(context=context)


def spin_until(executor, predicate, timeout=TIMEOUT_S):
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        executor.spin_once(timeout_sec=0.05)


class Probe:
    """The detector's (or camera's) surroundings: publishes its inputs, records its outputs."""

    def __init__(self, context, executor, nodes, status_topic="detector_node/status"):
        self.node = rclpy.create_node("probe", context=context)
        nodes.append(self.node)
        executor.add_node(self.node)
        self.executor = executor
        n = self.node
        self.image = n.create_publisher(Image, "image", contract.STREAM)
        self.info = n.create_publisher(CameraInfo, contract.CAMERA_INFO, contract.LATCHED)
        self.episode = n.create_publisher(EpisodeInfo, contract.EPISODE, contract.LATCHED)
        self.pose = n.create_publisher(PoseStamped, contract.CAMERA_POSE, contract.STREAM)
        self.features, self.statuses, self.images, self.infos = [], [], [], []
        n.create_subscription(FeaturePoints, contract.FEATURES, self.features.append, contract.STREAM)
        n.create_subscription(DetectorStatus, status_topic, self.statuses.append, contract.STATUS_QOS)
        n.create_subscription(Image, "image", self.images.append, contract.STREAM)
        n.create_subscription(CameraInfo, contract.CAMERA_INFO, self.infos.append, contract.LATCHED)

    def codes(self, code):
        """The statuses received with ``code``."""
        return [s for s in self.statuses if s.code == code]

    def connect(self, publisher, count=1):
        spin_until(self.executor, lambda: publisher.get_subscription_count() >= count)

    def send_camera_info(self, sensor=SENSOR, model=None, d=None):
        """The CameraInfo of ``sensor`` (K, its distortion), or with distortion_model / D replaced."""
        msg = camera_info_of(sensor, FRAME)
        if model is not None:
            msg.distortion_model = model
        if d is not None:
            msg.d = list(d)
        self.info.publish(msg)

    def send_episode(self, episode=3, seed=99):
        info = EpisodeInfo(episode=episode, rate_hz=RATE_HZ, seed=seed, lockstep=True)
        info.header.stamp = to_stamp(T0_NS)
        self.episode.publish(info)

    def send_image(self, image, iteration):
        """Publish an image (an array: mono8; or an Image) stamped as measurement ``iteration``;
        return the detector's status for it."""
        msg = array_to_image(image, "mono8") if isinstance(image, np.ndarray) else image
        stamp = T0_NS + iteration * PERIOD_NS
        msg.header.stamp = to_stamp(stamp)
        msg.header.frame_id = FRAME
        n = len(self.statuses)
        self.image.publish(msg)
        spin_until(self.executor, lambda: any(stamp_ns(s.header.stamp) == stamp for s in self.statuses[n:]))
        return next(s for s in self.statuses[n:] if stamp_ns(s.header.stamp) == stamp)


def _detector(context, executor, nodes, **params):
    overrides = [Parameter(k, value=v) for k, v in {"camera_info_qos": "latched", **params}.items()]
    node = DetectorNode(context=context, parameter_overrides=overrides)
    nodes.append(node)
    executor.add_node(node)
    return node


def _ready(ros, **params):
    context, executor, nodes = ros
    detector = _detector(context, executor, nodes, **params)
    probe = Probe(context, executor, nodes)
    probe.connect(probe.image)
    probe.connect(probe.info)
    probe.connect(probe.episode)
    probe.send_camera_info()
    probe.send_episode()
    spin_until(executor, lambda: probe.codes(DetectorStatus.WAITING_FOR_IMAGES) and detector.index.episode == 3)
    return detector, probe


def _pose_with_target_centre_at(x, y, depth=1.4):
    centre_c = np.array([(x - SENSOR.cx) * depth / SENSOR.fx, (y - SENSOR.cy) * depth / SENSOR.fy, depth])
    return make_pose(np.eye(3), np.array([0.0, 0.0, SCENE.goal_depth_m]) - centre_c)


def test_detector_publishes_the_corners_as_the_controllers_features(ros):
    detector, probe = _ready(ros)
    T = tasks.start_pose("t1", np.array(30.0))
    status = probe.send_image(RENDERER.render(T), iteration=4)
    spin_until(probe.executor, lambda: probe.features)
    f = probe.features[-1]
    assert status.code == DetectorStatus.OK and list(status.marker_ids) == [0] and status.processing_ms > 0
    assert stamp_ns(f.header.stamp) == T0_NS + 4 * PERIOD_NS and f.header.frame_id == FRAME
    assert (f.episode, f.iteration) == (3, 4) and (status.episode, status.iteration) == (3, 4)
    X_c = camera_points(T, SCENE.target_points)
    # Relative to the principal point, in the target's order: the simulator's own features.
    np.testing.assert_allclose(np.stack([f.u, f.v], -1), project(X_c), atol=0.05)
    np.testing.assert_allclose(f.depth, X_c[:, 2], rtol=1e-3)
    # A frame stamped before the episode's first measurement is a late frame of an earlier episode.
    stale = probe.send_image(RENDERER.render(T), iteration=-1)
    assert stale.code == DetectorStatus.STALE_IMAGE and stale.episode == 3
    probe.send_image(RENDERER.render(T), iteration=5)
    spin_until(probe.executor, lambda: len(probe.features) == 2)
    assert [m.iteration for m in probe.features] == [4, 5]


def test_raw_image_coordinates_on_request(ros):
    detector, probe = _ready(ros, coordinates="image", estimate_depth=False)
    T = tasks.start_pose("t2", np.array(-0.5))
    probe.send_image(RENDERER.render(T), iteration=0)
    spin_until(probe.executor, lambda: probe.features)
    f = probe.features[-1]
    np.testing.assert_allclose(np.stack([f.u, f.v], -1), RENDERER.corners(T)[0], atol=0.05)
    assert list(f.depth) == []


def test_images_without_the_target_give_a_status_and_no_features(ros):
    """No marker, a wrong marker, a marker cut by the border, the marker lost at the border:
    a status each, no features; the node keeps answering and detects the next good image."""
    detector, probe = _ready(ros)
    side = 55.7
    wrong = MarkerRenderer(marker=Marker(marker_id=9))
    cases = [
        (np.full((1024, 1024), 110, np.uint8), DetectorStatus.NO_MARKER, []),
        (wrong.render(np.eye(4)), DetectorStatus.WRONG_ID, [9]),
        # Cut by 3 px: decoded all the same (error correction), and refused by the border check.
        (RENDERER.render(_pose_with_target_centre_at(side / 2 - 3.0, 400.0)), DetectorStatus.PARTIAL_VIEW, [0]),
        (RENDERER.render(_pose_with_target_centre_at(side / 2 + 1.0, 400.0)), DetectorStatus.PARTIAL_VIEW, [0]),
    ]
    for k, (image, code, ids) in enumerate(cases):
        status = probe.send_image(image, iteration=k)
        assert (status.code, list(status.marker_ids), status.iteration) == (code, ids, k), status.message
        assert status.message
    # Seen near the border, then half outside (centre on the edge): lost at the border.
    near = probe.send_image(RENDERER.render(_pose_with_target_centre_at(side / 2 + 8.0, 400.0)), iteration=10)
    assert near.code == DetectorStatus.OK
    half_out = RENDERER.render(_pose_with_target_centre_at(-0.5, 400.0))
    assert detector.detector.detect(half_out).status == DetectionStatus.NO_MARKER  # this image alone
    lost = probe.send_image(half_out, iteration=11)
    assert lost.code == DetectorStatus.PARTIAL_VIEW and "lost at the image border" in lost.message
    # Seen in the middle, then gone: simply no marker.
    assert probe.send_image(RENDERER.render(np.eye(4)), iteration=12).code == DetectorStatus.OK
    assert probe.send_image(np.full((1024, 1024), 110, np.uint8), iteration=13).code == DetectorStatus.NO_MARKER
    good = probe.send_image(RENDERER.render(tasks.start_pose("t2", np.array(-0.5))), iteration=14)
    spin_until(probe.executor, lambda: len(probe.features) == 3)
    assert good.code == DetectorStatus.OK
    assert [f.iteration for f in probe.features] == [10, 12, 14]
    assert detector.images == 9


def test_waiting_for_camera_info_then_bad_images_are_reported(ros):
    context, executor, nodes = ros
    _detector(context, executor, nodes)
    probe = Probe(context, executor, nodes)
    spin_until(executor, lambda: any(s.code == DetectorStatus.WAITING_FOR_CAMERA_INFO for s in probe.statuses))
    probe.connect(probe.image)
    probe.connect(probe.info)
    image = RENDERER.render(np.eye(4))
    assert probe.send_image(image, iteration=0).code == DetectorStatus.WAITING_FOR_CAMERA_INFO
    probe.send_camera_info()
    spin_until(executor, lambda: probe.codes(DetectorStatus.WAITING_FOR_IMAGES))
    assert "1024 x 1024" in probe.codes(DetectorStatus.WAITING_FOR_IMAGES)[0].message
    bad = []
    bad.append(array_to_image(np.zeros((1024, 1024), np.float32), "32FC1"))
    small = array_to_image(np.full((480, 640), 110, np.uint8), "mono8")
    bad.append(small)
    truncated = array_to_image(image, "mono8")
    truncated.data = bytes(truncated.data)[:1000]
    bad.append(truncated)
    for k, msg in enumerate(bad, start=1):
        status = probe.send_image(msg, iteration=k)
        assert status.code == DetectorStatus.BAD_IMAGE, status.message
    assert "32FC1" in probe.statuses[-3].message and "camera_info says 1024 x 1024" in probe.statuses[-2].message
    assert probe.send_image(image, iteration=5).code == DetectorStatus.OK
    spin_until(executor, lambda: probe.features)
    assert len(probe.features) == 1
    # Without an EpisodeInfo, frames are episode 0 and counted in arrival order.
    assert (probe.features[0].episode, probe.features[0].iteration) == (0, 4)


@pytest.mark.parametrize("params,name", [
    ({"marker_id": 587}, "marker_id"),
    ({"refinement": "magic"}, "refinement"),
    ({"coordinates": "normalised"}, "coordinates"),
    ({"marker_size_m": 0.0}, "marker_size_m"),
])
def test_invalid_detector_parameters_are_refused_by_name(ros, params, name):
    context, executor, nodes = ros
    with pytest.raises(ParameterError, match=f"parameter '{name}'"):
        _detector(context, executor, nodes, **params)


# --- the camera node ------------------------------------------------------------------------------

def _camera(context, executor, nodes, **params):
    node = CameraNode(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    nodes.append(node)
    executor.add_node(node)
    return node


def _send_pose(probe, T, iteration):
    msg = PoseStamped()
    msg.header.stamp = to_stamp(T0_NS + iteration * PERIOD_NS)
    msg.header.frame_id = contract.GOAL_FRAME
    fill_pose(msg, T)
    n = len(probe.images)
    probe.pose.publish(msg)
    spin_until(probe.executor, lambda: len(probe.images) > n)
    return probe.images[-1]


def test_camera_node_renders_each_pose_with_its_stamp(ros):
    context, executor, nodes = ros
    camera = _camera(context, executor, nodes, noise_sigma=3.0, blur_sigma_px=0.5)
    probe = Probe(context, executor, nodes)
    spin_until(executor, lambda: probe.infos)
    info = probe.infos[-1]
    assert (info.width, info.height, info.header.frame_id) == (1024, 1024, FRAME)
    assert list(info.k) == [780.0, 0.0, 511.5, 0.0, 780.0, 511.5, 0.0, 0.0, 1.0]
    probe.connect(probe.pose)
    probe.connect(probe.episode)
    probe.send_episode(episode=3, seed=1234)
    spin_until(executor, lambda: camera.index.seed == 1234)
    T = tasks.start_pose("t4", np.array(30.0))
    image = _send_pose(probe, T, iteration=7)
    assert stamp_ns(image.header.stamp) == T0_NS + 7 * PERIOD_NS and image.header.frame_id == FRAME
    assert (image.encoding, image.width, image.height, image.step) == ("mono8", 1024, 1024, 1024)
    expected = MarkerRenderer(appearance=Appearance(noise_sigma=3.0, blur_sigma_px=0.5)).render(T, seed=1234, iteration=7)
    np.testing.assert_array_equal(image_to_array(image), expected)
    assert camera.frames == 1


def test_camera_node_sensor_parameters(ros):
    context, executor, nodes = ros
    _camera(context, executor, nodes, width=640, height=480, focal_px=600.0, principal_point=[300.0, 250.0],
            encoding="bgr8")
    probe = Probe(context, executor, nodes)
    spin_until(executor, lambda: probe.infos)
    assert list(probe.infos[-1].k) == [600.0, 0.0, 300.0, 0.0, 600.0, 250.0, 0.0, 0.0, 1.0]
    probe.connect(probe.pose)
    image = _send_pose(probe, np.eye(4), iteration=0)
    rgb = image_to_array(image)
    assert image.encoding == "bgr8" and rgb.shape == (480, 640, 3)
    expected = MarkerRenderer(sensor=Sensor(640, 480, 600.0, 600.0, 300.0, 250.0)).render(np.eye(4))
    np.testing.assert_array_equal(rgb[..., 1], expected)


def test_camera_then_detector_give_the_simulators_features(ros):
    """pose -> camera_node -> image -> detector_node -> features, for several poses of the tasks."""
    context, executor, nodes = ros
    camera = _camera(context, executor, nodes)
    _detector(context, executor, nodes)
    probe = Probe(context, executor, nodes)
    probe.connect(probe.pose)
    spin_until(executor, lambda: probe.codes(DetectorStatus.WAITING_FOR_IMAGES) and camera.count_subscribers("image") == 2)
    starts = [("t1", 30.0), ("t1", 150.0), ("t2", -0.5), ("t2", 0.5), ("t3", 20.0), ("t4", 40.0)]
    for k, (task, value) in enumerate(starts):
        T = tasks.start_pose(task, np.array(value))
        _send_pose(probe, T, k)
        spin_until(executor, lambda: len(probe.features) > k)
        f = probe.features[-1]
        X_c = camera_points(T, SCENE.target_points)
        np.testing.assert_allclose(np.stack([f.u, f.v], -1), project(X_c), atol=0.06, err_msg=task)
        assert stamp_ns(f.header.stamp) == T0_NS + k * PERIOD_NS and f.iteration == k


# --- lens distortion -------------------------------------------------------------------------------

@pytest.mark.parametrize("model", LENSES)
def test_detector_removes_the_lens_distortion_camera_info_carries(ros, model):
    """camera_info with plumb_bob, rational_polynomial or equidistant distortion: the detector's
    features are the pinhole features of K (the simulator's), and the depths the true ones."""
    detector, probe = _ready(ros)
    sensor = dataclasses.replace(SENSOR, distortion=LENSES[model])
    probe.send_camera_info(sensor)
    spin_until(probe.executor, lambda: detector._lens is not None)
    renderer = MarkerRenderer(sensor=sensor)
    T = _pose_with_target_centre_at(850.0, 180.0)
    assert np.max(np.abs(renderer.corners(T)[0] - renderer.corners(T, rectified=True)[0])) > 20.0
    status = probe.send_image(renderer.render(T), iteration=1)
    assert status.code == DetectorStatus.OK, status.message
    spin_until(probe.executor, lambda: probe.features)
    f = probe.features[-1]
    X_c = camera_points(T, SCENE.target_points)
    np.testing.assert_allclose(np.stack([f.u, f.v], -1), project(X_c), atol=0.05)
    np.testing.assert_allclose(f.depth, X_c[:, 2], rtol=2e-3)


def test_a_camera_info_the_detector_cannot_use_is_refused(ros):
    """An unknown distortion model, a wrong coefficient count or a lens model that folds over the
    image: a BAD_CAMERA_INFO status naming it, then for every image no features (never points
    published as if undistorted) until a usable camera_info comes."""
    detector, probe = _ready(ros)
    image = RENDERER.render(tasks.start_pose("t1", np.array(30.0)))
    for k, (model, d, text) in enumerate([("fov", [0.9], "distortion model 'fov' is not supported"),
                                          ("plumb_bob", [0.1, 0.0, 0.0, 0.0], "plumb_bob takes 5 coefficients (D), got 4"),
                                          ("plumb_bob", [-0.5, 0.0, 0.0, 0.0, 0.0], "is not invertible over the 1024 x 1024 px image")]):
        probe.send_camera_info(model=model, d=d)
        spin_until(probe.executor, lambda: probe.codes(DetectorStatus.BAD_CAMERA_INFO) and text in probe.codes(
            DetectorStatus.BAD_CAMERA_INFO)[-1].message)
        status = probe.send_image(image, iteration=k)
        assert status.code == DetectorStatus.BAD_CAMERA_INFO and text in status.message, status.message
    probe.executor.spin_once(timeout_sec=0.1)
    assert probe.features == []
    probe.send_camera_info()
    spin_until(probe.executor, lambda: len(probe.codes(DetectorStatus.WAITING_FOR_IMAGES)) >= 2)
    assert probe.send_image(image, iteration=5).code == DetectorStatus.OK
    spin_until(probe.executor, lambda: probe.features)
    assert probe.features[-1].iteration == 5


def test_camera_node_renders_through_its_lens_and_a_detector_on_sensor_data_follows(ros):
    """A camera shaped like a real driver's: bgr8 through a plumb_bob lens, camera_info best effort
    with every image (its stamp, before it), frame camera_color_optical_frame. A detector on
    sensor-data QoS, in image coordinates, gives the rectified corners of K."""
    context, executor, nodes = ros
    frame = "camera_color_optical_frame"
    lens = LENSES["plumb_bob"]
    camera = _camera(context, executor, nodes, encoding="bgr8", frame_id=frame, camera_info_qos="sensor_data",
                     distortion_model="plumb_bob", distortion_coefficients=list(lens.coefficients))
    detector = _detector(context, executor, nodes, camera_info_qos="sensor_data", input_qos="sensor_data",
                         coordinates="image", estimate_depth=False)
    probe = Probe(context, executor, nodes)
    infos = []
    probe.node.create_subscription(CameraInfo, contract.CAMERA_INFO, infos.append, contract.SENSOR)
    probe.connect(probe.pose)
    spin_until(executor, lambda: camera.count_subscribers("image") >= 2 and camera.count_subscribers(contract.CAMERA_INFO) >= 2)
    assert probe.infos == []  # not latched: a reliable subscriber does not even match
    sensor = dataclasses.replace(SENSOR, distortion=lens)
    renderer = MarkerRenderer(sensor=sensor)
    T = tasks.start_pose("t4", np.array(40.0))
    for k in range(5):  # the first image may reach the detector before its camera_info
        image = _send_pose(probe, T, k)
        stamp = T0_NS + k * PERIOD_NS
        spin_until(executor, lambda: any(stamp_ns(s.header.stamp) == stamp for s in probe.statuses))
        if probe.features:
            break
    assert probe.features, [s.message for s in probe.statuses]
    info = next(i for i in infos if stamp_ns(i.header.stamp) == stamp_ns(image.header.stamp))
    assert (info.distortion_model, list(info.d), info.header.frame_id) == ("plumb_bob", list(lens.coefficients), frame)
    assert list(info.k) == list(info.p[:3]) + list(info.p[4:7]) + list(info.p[8:11])  # P = K
    assert image.encoding == "bgr8" and image.header.frame_id == frame
    np.testing.assert_array_equal(image_to_array(image)[..., 1], renderer.render(T))
    f = probe.features[-1]
    assert f.header.frame_id == frame and detector.images >= 1
    np.testing.assert_allclose(np.stack([f.u, f.v], -1), renderer.corners(T, rectified=True)[0], atol=0.05)


@pytest.mark.parametrize("params,text", [
    ({"distortion_coefficients": [0.1, 0.0, 0.0, 0.0]}, "plumb_bob takes 5 coefficients (or none)"),
    ({"distortion_model": "equidistant", "distortion_coefficients": [0.1, 0.0, 0.0, 0.0, 0.0]}, "takes 4"),
    ({"distortion_model": "fov"}, "one of plumb_bob, rational_polynomial, equidistant"),
    ({"distortion_coefficients": [-0.5, 0.0, 0.0, 0.0, 0.0]}, "not invertible over the 1024 x 1024 px sensor"),
])
def test_invalid_camera_lens_parameters_are_refused_by_name(ros, params, text):
    context, executor, nodes = ros
    with pytest.raises(ParameterError, match=r"parameter 'distortion_\w+'") as exc:
        _camera(context, executor, nodes, **params)
    assert text in str(exc.value)


@pytest.mark.parametrize("model", LENSES)
@pytest.mark.parametrize("appearance,median_max,worst_max", [
    (Appearance(), 0.02, 0.1),
    (NOISY, 0.06, 0.3),
], ids=["clean", "noise4-blur0.8"])
def test_detected_corners_through_every_lens_over_many_poses(model, appearance, median_max, worst_max, record_property):
    """The accuracy test of tests/test_perception.py (same bounds) through each lens model, the
    corners compared in the rectified image (no rclpy; in this tier for its run time)."""
    errors, _ = distorted_corner_errors(model, appearance, 25, seed=17)
    median, worst = float(np.median(errors)), float(np.max(errors))
    record_property("median_corner_error_px", median)
    record_property("worst_corner_error_px", worst)
    print(f"\n{model} {appearance}: corner error median {median:.4f} px, worst {worst:.4f} px")
    assert median < median_max and worst < worst_max
