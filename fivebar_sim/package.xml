<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fivebar_sim</name>
  <version>0.1.0</version>
  <description>Five-bar (DexTAR-like) plant: closed-form kinematics, closed-chain dynamics (Pinocchio), sensors, plant node</description>
  <maintainer email="fivebar-cell@example.com">fivebar-cell developers</maintainer>
  <license>Apache-2.0</license>

  <!-- every import is declared (test/test_fivebar_sim_package.py); pip-only ones: ros2_ws/README.md -->
  <exec_depend>fivebar_msgs_py</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
