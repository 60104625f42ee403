<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>vs_orchestrator</name>
  <version>0.1.0</version>
  <description>The vs-orchestrate command: episodes, sweeps and ablations on the batch engine or the node graph, and gain calibration.</description>
  <maintainer email="maintainers@vs-workbench.dev">VS Workbench Maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>python3-setuptools</buildtool_depend>

  <depend>vs_core</depend>
  <exec_depend>vs_interfaces</exec_depend>
  <exec_depend>vs_graph</exec_depend>
  <exec_depend>vs_sim</exec_depend>
  <exec_depend>vs_controllers</exec_depend>
  <exec_depend>vs_metrics</exec_depend>
  <exec_depend>vs_perception</exec_depend>
  <exec_depend>vs_report</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-pandas</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- pyarrow: pip only (rosdistro has no rosdep key); pinned in requirements.lock -->
  <!-- distributed: pip only (rosdistro has no rosdep key), for the sweep on a Dask cluster; pinned in requirements.lock -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
