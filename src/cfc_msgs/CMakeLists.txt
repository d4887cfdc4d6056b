cmake_minimum_required(VERSION 3.16)
project(cfc_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

include("${CMAKE_CURRENT_LIST_DIR}/../../cmake/python_only.cmake")
rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/VehicleCommand.msg"
  "msg/VehicleState.msg"
  "msg/EdgeForce.msg"
  "msg/FormationForce.msg"
  "msg/EdgeState.msg"
  "msg/FormationEnergy.msg"
  "msg/LeaderProgress.msg"
  "msg/StepAck.msg"
  "msg/Obstacle.msg"
  "msg/ObstacleArray.msg"
  "msg/ObstacleForce.msg"
  "msg/VehicleForce.msg"
  "msg/FormationChange.msg"
  "srv/ChangeFormation.srv"
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs
)
cfc_python_only_unity_build()

ament_export_dependencies(rosidl_default_runtime)
ament_package()

# The wheels' CMake targets name include folders of their build machine: drop those.
include("${CMAKE_CURRENT_LIST_DIR}/../../cmake/wheel_include_fix.cmake")
