"""The process around every node (vs_graph.runtime.run_node)."""
import os

import pytest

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
