cmake_minimum_required(VERSION 3.10)
project(sbj_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(trajectory_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ImpactDeviation.msg"
  "msg/ImpactSchedule.msg"
  "msg/BallState.msg"
  "msg/CommanderStatus.msg"
  "msg/PushEvent.msg"
  "msg/PathTrace.msg"
  "msg/NodeClaim.msg"
  "srv/GetPaddleTrajectory.srv"
  "srv/ApplyPush.srv"
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs trajectory_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
