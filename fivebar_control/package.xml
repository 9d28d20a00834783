<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fivebar_control</name>
  <version>0.1.0</version>
  <description>Trajectory generator, supervisor, CTC and virtual-constraint controllers, recorder and the fivebar CLI</description>
  <maintainer email="fivebar-cell@example.com">fivebar-cell developers</maintainer>
  <license>Apache-2.0</license>

  <!-- every import is declared (test/test_fivebar_control_package.py); mcap, lz4, zstandard, dask and
       pyarrow have no rosdep key: pip, from ros2_ws/pip-requirements.txt (ros2_ws/README.md) -->
  <exec_depend>fivebar_msgs_py</exec_depend>
  <exec_depend>fivebar_sim</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
