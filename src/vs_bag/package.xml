<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>vs_bag</name>
  <version>0.1.0</version>
  <description>MCAP bags of episodes: a streaming reader, CDR decoding, and the vs-bag tools (info, metrics, plot, export, replay).</description>
  <maintainer email="maintainers@vs-workbench.dev">VS Workbench Maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>python3-setuptools</buildtool_depend>

  <exec_depend>vs_core</exec_depend>
  <exec_depend>vs_graph</exec_depend>
  <exec_depend>vs_interfaces</exec_depend>
  <exec_depend>vs_controllers</exec_depend>
  <exec_depend>vs_metrics</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- mcap: pip only (rosdistro has no rosdep key); pinned in requirements.lock -->
  <!-- lz4: pip only (rosdistro has no rosdep key); pinned in requirements.lock -->
  <!-- zstandard: pip only (rosdistro has no rosdep key); pinned in requirements.lock -->
  <!-- pyarrow: pip only (rosdistro has no rosdep key); pinned in requirements.lock -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
