cmake_minimum_required(VERSION 3.16)
project(tf2_msgs)

# Only tf2_msgs/msg/TFMessage, from its standard definition (ROS 2 Jazzy's geometry2),
# so that /tf has the type name and type hash every ROS 2 tool expects: the wheels from
# PyPI have no tf2_msgs. Built and installed into .venv by scripts/setup, like cfc_msgs.
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)

include("${CMAKE_CURRENT_LIST_DIR}/../../cmake/python_only.cmake")
rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TFMessage.msg"
  DEPENDENCIES geometry_msgs
)
cfc_python_only_unity_build()

ament_export_dependencies(rosidl_default_runtime)
ament_package()

# The wheels' CMake targets name include folders of their build machine: drop those.
include("${CMAKE_CURRENT_LIST_DIR}/../../cmake/wheel_include_fix.cmake")
