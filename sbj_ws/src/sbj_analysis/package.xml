<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sbj_analysis</name>
  <version>0.1.0</version>
  <description>Offline analysis of SBJ recordings (deviation statistics, amplitude steps, push recovery, ball drops, service latency, plots) and system identification from held-paddle swings. Needs rosbags, numpy and matplotlib, no ROS; sbj_model (and casadi) only for the nominal trajectory and identification.</description>
  <maintainer email="maintainers@sbj-robot.org">SBJ maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-pil</exec_depend>
  <!-- rosbags and mcap come from PyPI (requirements/python.in); they have no rosdep key. -->
  <exec_depend>sbj_model</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- test_html_report.py also opens report.html in Debian's chromium through playwright
       (PyPI); without either that test is skipped and says what to install. -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
