<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>vs_metrics</name>
  <version>0.1.0</version>
  <description>Episode metrics recorder node and result aggregation.</description>
  <maintainer email="maintainers@vs-workbench.dev">VS Workbench Maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>python3-setuptools</buildtool_depend>

  <depend>vs_core</depend>
  <depend>vs_interfaces</depend>
  <depend>vs_graph</depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- mcap: pip only (rosdistro has no rosdep key); the recorder's MCAP records; pinned in requirements.lock -->
  <!-- zstandard: pip only (rosdistro has no rosdep key); zstd chunks in rosbags' storage mode; pinned in requirements.lock -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
