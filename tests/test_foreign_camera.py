"""A foreign camera pipeline (docs/real-robot.md): a USB camera driver's topics -> detector_node ->
ibvs_node -> cmd_twist, the loop closed through the simulator at a fixed rate.

The "driver" is plain rclpy in this test, publishing as usb_cam does: ``image_raw`` (bgr8, through a
plumb_bob lens) and ``camera_info`` (best effort, volatile, one per frame, stamped as its image) in
frame ``camera_color_optical_frame``, 640 x 480 with the principal point off the image centre. Its
pixels are vs_sim.render's of the simulator's camera_pose. The detector and the controller get only
what a user sets for such a camera (remaps, QoS, the pixel convention, the twist's frame, speed
limits); everything else is their real-robot default (mode regulate, disengaged at start, smoothing).
The simulator lives in its own namespace (``/sim``): its exact features, camera_info and goal are
not part of the pipeline; only its ``cmd_twist`` input is the controller's output.

The goal is taught: the camera starts at the goal pose (task t2 at 0 m), ``~/capture_goal`` takes
what the detector sees there. "Moving the marker" is restarting the simulator's episode from another
pose (the controller's goal stays the captured one and the detector numbers frames on regardless).
The oracle of convergence is the simulator's camera pose: back at the pose the goal was taught at.
"""

import math
import time

import numpy as np
import pytest

pytestmark = pytest.mark.system

FRAME = "camera_color_optical_frame"
WIDTH, HEIGHT, FX, FY, CX, CY = 640, 480, 600.0, 600.0, 325.0, 236.0
DISTORTION = (-0.12, 0.05, 0.001, -0.0005, 0.0)
RATE_HZ = 30.0
GOAL_DEPTH_M = 0.7
PHASE_TIMEOUT_S = 30.0
# Back where the goal was taught, within what success_px (1 px mean error) allows: the marker's corners
# are 61 px from its centre at 0.7 m (f = 600 px), so 1 px is 11 mm of depth or 0.9 deg of roll.
TAUGHT_M, TAUGHT_DEG = 0.015, 1.0


def _pose(msg) -> np.ndarray:
    from vs_graph.convert import pose_matrix

    return pose_matrix(msg)


def _at_goal(T: np.ndarray) -> tuple[float, float]:
    """Distance [m] and angle [deg] of camera pose T from the goal pose (identity)."""
    angle = math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(T[:3, :3]) - 1.0) / 2.0))))
    return float(np.linalg.norm(T[:3, 3])), angle


def _twist_norm(msg) -> float:
    t = msg.twist
    return math.sqrt(sum(v * v for v in (t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z)))


class Driver:
    """A camera driver as usb_cam publishes: camera_info then image_raw, both sensor-data QoS.

    As a camera, it images the newest pose and never a backlog (a depth-1 subscription), and it renders
    with 2 x 2 samples per pixel: the renderer's default 6 x 6 costs about 40 ms per frame through the
    lens, more than a 30 Hz period, and this process runs the whole pipeline on one thread.
    """

    def __init__(self, context):
        import cv2
        import rclpy
        from geometry_msgs.msg import PoseStamped
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
        from sensor_msgs.msg import CameraInfo, Image

        from vs_core.lens import Distortion
        from vs_core.scene import Scene
        from vs_graph import contract
        from vs_graph.image_conversion import array_to_image
        from vs_sim.render import Appearance, MarkerRenderer, Sensor

        self._cv2, self._array_to_image = cv2, array_to_image
        self.renderer = MarkerRenderer(Sensor(WIDTH, HEIGHT, FX, FY, CX, CY, Distortion("plumb_bob", DISTORTION)),
                                       scene=Scene(goal_depth_m=GOAL_DEPTH_M), appearance=Appearance(supersampling=2))
        self.node = n = rclpy.create_node("usb_cam", context=context)
        self.info = CameraInfo(width=WIDTH, height=HEIGHT, distortion_model="plumb_bob", d=list(DISTORTION),
                               k=[FX, 0.0, CX, 0.0, FY, CY, 0.0, 0.0, 1.0],
                               r=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                               p=[FX, 0.0, CX, 0.0, 0.0, FY, CY, 0.0, 0.0, 0.0, 1.0, 0.0])
        self._image_pub = n.create_publisher(Image, "image_raw", qos_profile_sensor_data)
        self._info_pub = n.create_publisher(CameraInfo, "camera_info", qos_profile_sensor_data)
        newest = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
        n.create_subscription(PoseStamped, "/sim/" + contract.CAMERA_POSE, self._on_pose, newest)
        self.frames = 0

    def _on_pose(self, msg) -> None:
        grey = self.renderer.render(_pose(msg))
        image = self._array_to_image(self._cv2.cvtColor(grey, self._cv2.COLOR_GRAY2BGR), "bgr8")
        image.header.stamp = msg.header.stamp
        image.header.frame_id = FRAME
        self.info.header = image.header
        self._info_pub.publish(self.info)
        self._image_pub.publish(image)
        self.frames += 1


class Observer:
    """What the test sees: the controller's twists and statuses, the simulator's camera poses."""

    def __init__(self, context, status_topic: str):
        import rclpy
        from geometry_msgs.msg import PoseStamped, TwistStamped
        from std_srvs.srv import SetBool, Trigger
        from vs_interfaces.msg import ControllerStatus
        from vs_interfaces.srv import StartEpisode

        from vs_graph import contract

        self.node = n = rclpy.create_node("foreign_camera_test", context=context)
        self.twists, self.statuses, self.poses = [], [], []
        n.create_subscription(TwistStamped, contract.CMD_TWIST, self.twists.append, contract.COMMANDS)
        n.create_subscription(ControllerStatus, status_topic, self.statuses.append, contract.STATUS_QOS)
        n.create_subscription(PoseStamped, "/sim/" + contract.CAMERA_POSE, lambda m: self.poses.append(_pose(m)),
                              contract.STREAM)
        controller = status_topic.rsplit("/", 1)[0]
        self.start = n.create_client(StartEpisode, "/sim/" + contract.START_EPISODE)
        self.enable = n.create_client(SetBool, controller + "/enable")
        self.capture = n.create_client(Trigger, controller + "/capture_goal")


def test_a_usb_camera_pipeline_is_taught_engaged_servoes_again_and_stops(ros_domain_id):
    from rclpy.parameter import Parameter
    from std_srvs.srv import SetBool, Trigger
    from vs_interfaces.msg import ControllerStatus as S
    from vs_interfaces.srv import StartEpisode

    from ros_helpers import Stepper, private_context
    from vs_controllers.controller_node import ControllerNode
    from vs_perception.detector_node import DetectorNode
    from vs_sim.sim_node import SimNode

    def params(**values):
        return [Parameter(k, value=v) for k, v in values.items()]

    with private_context(ros_domain_id) as context:
        sim = SimNode(context=context, namespace="sim", cli_args=["--ros-args", "-r", "cmd_twist:=/cmd_twist"],
                      parameter_overrides=params(rate_hz=RATE_HZ, goal_depth_m=GOAL_DEPTH_M))
        driver = Driver(context)
        detector = DetectorNode(context=context, cli_args=["--ros-args", "-r", "image:=image_raw"],
                                parameter_overrides=params(camera_info_qos="sensor_data", coordinates="image"))
        controller = ControllerNode("ibvs", context=context, parameter_overrides=params(
            control_rate_hz=RATE_HZ, output_frame=FRAME, max_linear_speed=0.1, max_angular_speed=0.3))
        seen = Observer(context, "/ibvs_node/status")
        steps = Stepper(context, sim, driver.node, detector, controller, seen.node)
        try:
            def call(client, request):
                steps.until(client.service_is_ready, PHASE_TIMEOUT_S, f"service {client.srv_name}")
                future = client.call_async(request)
                steps.until(future.done, PHASE_TIMEOUT_S, f"the answer of {client.srv_name}")
                return future.result()

            def start(episode, task, value):
                response = call(seen.start, StartEpisode.Request(episode=episode, method="ibvs", task=task, value=value,
                                                                 depth_mode="true", max_iterations=100_000))
                assert response.accepted, response.message
                return len(seen.statuses), len(seen.twists)

            def until_status(since, condition, what):
                steps.until(lambda: any(condition(s) for s in seen.statuses[since:]), PHASE_TIMEOUT_S, what)
                return next(i for i in range(since, len(seen.statuses)) if condition(seen.statuses[i]))

            deadline = time.monotonic() + 120.0  # the whole test's hang guard

            # Teach: the camera at the goal pose; the controller, disengaged, commands nothing.
            start(0, "t2", 0.0)
            until_status(0, lambda s: s.code == S.WAITING_FOR_GOAL and s.iteration >= 3,
                         "features at the controller")
            taught = call(seen.capture, Trigger.Request())
            for _ in range(3):  # a loaded machine may answer after the features aged past command_timeout_s:
                if taught.success or " old (command_timeout_s" not in taught.message:  # the refusal is right,
                    break                                                               # so teach again
                steps.spin_for(0.1)
                taught = call(seen.capture, Trigger.Request())
            assert taught.success, taught.message
            assert "goal captured: 4 points" in taught.message and "their depths" in taught.message
            assert len(controller.get_parameter("goal_u").value) == 4
            assert seen.twists == []

            # The marker moves (the camera is 0.2 m closer): an error, still no motion until engaged.
            s0, _ = start(1, "t2", 0.2)
            until_status(s0, lambda s: s.code == S.DISENGAGED and s.error_px > 10.0, "the error, disengaged")
            assert seen.twists == []
            assert call(seen.enable, SetBool.Request(data=True)).success
            s1, t1 = len(seen.statuses), len(seen.twists)
            done = until_status(s1, lambda s: s.code == S.HALTED_SUCCESS, "convergence")
            assert any(s.code == S.OK for s in seen.statuses[s1:done])
            moving = [m for m in seen.twists[t1:] if _twist_norm(m) > 0.0]
            assert moving and all(m.header.frame_id == FRAME for m in moving)
            assert max(abs(m.twist.linear.x) for m in moving) <= 0.1 + 1e-9  # the speed limit
            distance, angle = _at_goal(seen.poses[-1])
            assert distance < TAUGHT_M and angle < TAUGHT_DEG, (distance, angle)

            # The marker moves again (30 deg about the optical axis): it servoes again and re-converges.
            s2, t2 = start(2, "t1", 30.0)
            resumed = until_status(s2, lambda s: s.code == S.OK and s.error_px > 3.0, "servoing again")
            done = until_status(resumed, lambda s: s.code == S.HALTED_SUCCESS, "convergence again")
            assert any(_twist_norm(m) > 0.0 for m in seen.twists[t2:])
            assert seen.statuses[done].error_px < 1.0
            distance, angle = _at_goal(seen.poses[-1])
            assert distance < TAUGHT_M and angle < TAUGHT_DEG, (distance, angle)

            # Disengaged while it servoes: exactly one zero twist, then none; the camera stops.
            s3, _ = start(3, "t2", 0.2)
            steps.until(lambda: sum(s.code == S.OK for s in seen.statuses[s3:]) >= 5
                        and _twist_norm(seen.twists[-1]) > 0.0, PHASE_TIMEOUT_S, "servoing")
            t3 = len(seen.twists)
            answer = call(seen.enable, SetBool.Request(data=False))
            assert answer.success and "zero twist sent" in answer.message
            s4 = len(seen.statuses)
            steps.until(lambda: sum(s.code == S.DISENGAGED for s in seen.statuses[s4:]) >= 15, PHASE_TIMEOUT_S,
                        "features answered, disengaged")
            after = seen.twists[t3:]
            zeros = [i for i, m in enumerate(after) if _twist_norm(m) == 0.0]
            assert len(zeros) == 1 and zeros[0] == len(after) - 1, [_twist_norm(m) for m in after]
            assert len(seen.poses) > 5 and all(np.array_equal(p, seen.poses[-1]) for p in seen.poses[-5:])
            distance, _ = _at_goal(seen.poses[-1])
            assert distance > 0.01  # stopped on the way, not at the goal
            assert time.monotonic() < deadline
        finally:
            steps.close()
