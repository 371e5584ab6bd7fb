<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sbj_sim</name>
  <version>0.1.0</version>
  <description>Simulator of the SBJ: plant, ball, sensors, pushes, offline closed loop and the sim node.</description>
  <maintainer email="maintainers@sbj-robot.org">SBJ maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sbj_interfaces</exec_depend>
  <exec_depend>sbj_model</exec_depend>
  <exec_depend>sbj_planner</exec_depend>
  <exec_depend>sbj_ros</exec_depend>
  <exec_depend>sbj_analysis</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
