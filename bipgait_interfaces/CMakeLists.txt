cmake_minimum_required(VERSION 3.8)
project(bipgait_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(trajectory_msgs REQUIRED)
find_package(action_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/PlannedStep.msg"
  "msg/WalkState.msg"
  "srv/GetGait.srv"
  "srv/SetSpeed.srv"
  "action/ComputeGait.action"
  DEPENDENCIES builtin_interfaces trajectory_msgs action_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
