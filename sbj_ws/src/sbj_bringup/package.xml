<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sbj_bringup</name>
  <version>0.1.0</version>
  <description>Parameter files, launch files and the demo orchestration of the SBJ.</description>
  <maintainer email="maintainers@sbj-robot.org">SBJ maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>sbj_sim</exec_depend>
  <exec_depend>sbj_analysis</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>sbj_planner</exec_depend>
  <exec_depend>sbj_driver</exec_depend>
  <exec_depend>sbj_ros</exec_depend>
  <exec_depend>sbj_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- foxglove-sdk, rosbags and websockets come from PyPI (requirements/python.in): no rosdep keys. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
