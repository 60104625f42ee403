"""The process around every node (vs_graph.runtime.run_node): the discovery range, bad arguments and params
files before any node is made (exit 2), an internal error (exit 3), read-only parameters."""
import os

import pytest

from vs_controllers.parameters import GOAL_PARAMETERS

pytestmark = pytest.mark.node


def test_a_node_started_without_a_discovery_range_keeps_dds_on_this_host(monkeypatch, ros_domain_id):
    """``ros2 run`` from a shell without the variable: run_node sets LOCALHOST before rclpy.init, so
    the context (and DDS) is created with it; an explicit value (SUBNET for a remote arm) is kept."""
    from vs_graph.params import ParameterError
    from vs_graph.runtime import DISCOVERY_RANGE_ENV, run_node

    seen = []

    def make_node(context):
        seen.append(os.environ.get(DISCOVERY_RANGE_ENV))
        raise ParameterError("stop here")

    monkeypatch.delenv(DISCOVERY_RANGE_ENV)
    assert run_node(make_node, [], "probe") == 2
    assert seen == ["LOCALHOST"]


def test_params_files_are_read_from_the_ros_argument_sections_only():
    from vs_graph.runtime import params_files

    argv = ["prog", "--params-file", "not_ros.yaml", "--ros-args", "-p", "x:=1", "--params-file", "a.yaml", "--",
            "--params-file", "after.yaml", "--ros-args", "--params-file", "b.yaml", "--params-file"]
    assert params_files(argv) == ["a.yaml", "b.yaml"]


def test_a_node_that_fails_inside_is_exit_code_3_with_its_traceback(capsys, ros_domain_id):
    """Not bad input: an internal error says so (exit 3), with the traceback that locates it."""
    from vs_graph.runtime import EXIT_INTERNAL, run_node

    def make_node(context):
        raise RuntimeError("a bug")

    assert run_node(make_node, ["probe"], "probe") == EXIT_INTERNAL
    err = capsys.readouterr().err
    assert "Traceback" in err and err.strip().splitlines()[-1] == "probe: internal error: RuntimeError: a bug"


def test_bad_arguments_stop_before_any_node_is_made(capsys, ros_domain_id, tmp_path):
    from vs_graph.runtime import EXIT_BAD_INPUT, run_node

    made = []
    (tmp_path / "bad.yaml").write_text("x: [1\n")
    for argv, words in ((["prog", "extra"], "unexpected argument(s) extra"),
                        (["prog", "--ros-args", "--params-file", str(tmp_path / "bad.yaml")], "bad.yaml: not YAML at line 2"),
                        (["prog", "--ros-args", "--params-file", str(tmp_path)], "is a directory"),
                        (["prog", "--ros-args", "-p", "x"], "Couldn't parse parameter override rule")):
        assert run_node(lambda context: made.append(context), argv, "probe") == EXIT_BAD_INPUT
        (line,) = capsys.readouterr().err.strip().splitlines()
        assert line.startswith("probe: ") and words in line, line
    assert made == []


@pytest.mark.parametrize("make", ["controller", "sim", "camera", "metrics", "detector"])
def test_every_parameter_of_every_node_is_refused_at_run_time_with_a_reason(ros_domain_id, tmp_path, make):
    """Parameters are read-only (vs_graph.params.declare): set_parameters, which serves `ros2 param set`,
    refuses each with rclpy's reason, whatever the value, and the node keeps the value it started with."""
    import rclpy
    from rclpy.exceptions import ParameterUninitializedException
    from rclpy.parameter import Parameter

    from ros_helpers import private_context

    with private_context(ros_domain_id) as context:
        if make == "controller":
            from vs_controllers.controller_node import ControllerNode as Node
        elif make == "sim":
            from vs_sim.sim_node import SimNode as Node
        elif make == "camera":
            from vs_sim.camera_node import CameraNode as Node
        elif make == "metrics":
            from vs_metrics.metrics_node import MetricsNode as Node
        else:
            from vs_perception.detector_node import DetectorNode as Node
        kwargs = {"method": "ibvs"} if make == "controller" else {}
        overrides = [Parameter("bag_dir", value=str(tmp_path))] if make == "metrics" else []
        node = Node(context=context, parameter_overrides=overrides, **kwargs)
        def values():
            out = {}
            for name in node.cfg:
                try:
                    out[name] = node.get_parameter(name).value
                except ParameterUninitializedException:  # an array left empty: statically typed, no value
                    out[name] = None
            return out

        try:
            before = values()
            results = node.set_parameters([Parameter(n, value=1e300) for n in node.cfg])
            assert [r.successful for r in results] == [False] * len(node.cfg)
            writable = GOAL_PARAMETERS if make == "controller" else ()  # the node writes the goal in force
            assert all("read-only" in r.reason for n, r in zip(node.cfg, results) if n not in writable), \
                [r.reason for r in results]
            if writable:
                goal = node.set_parameters([Parameter(n, value=[1.0, 2.0, 3.0]) for n in writable])
                assert not any(r.successful for r in goal) and all("goal in force" in r.reason for r in goal)
            assert values() == before
        finally:
            node.destroy_node()
        assert rclpy.ok(context=context)
