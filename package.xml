<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>maglev_ros</name>
  <version>0.1.0</version>
  <description>
    Hardware-in-the-loop-style ROS 2 testbed for the electromagnetic suspension of a high-speed
    EMS maglev vehicle under aerodynamic lift: nonlinear plant, aerodynamics, sensor, controller
    and stability-monitor nodes, critical-speed analysis, MCAP recording, replay and rerun view.
  </description>
  <maintainer email="maglev_ros@example.com">maglev_ros developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- Not in rosdep on every platform: installed from PyPI by requirements.txt. -->
  <!-- mcap, mcap-ros2-support, rerun-sdk -->

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
