<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sbj_driver</name>
  <version>0.1.0</version>
  <description>Hardware driver of the SBJ over CANopen (CiA 402 linear motor, CiA 406 pendulum encoder), with a drive emulator coupled to the sbj_sim plant.</description>
  <maintainer email="maintainers@sbj-robot.org">SBJ maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>sbj_interfaces</exec_depend>
  <exec_depend>sbj_model</exec_depend>
  <exec_depend>sbj_ros</exec_depend>
  <!-- the emulator only (emulate:=true): its world is the sbj_sim plant -->
  <exec_depend>sbj_sim</exec_depend>
  <exec_depend>python3-can</exec_depend>
  <!-- canopen 2.4 comes from PyPI (requirements/python.in): no rosdep key -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
