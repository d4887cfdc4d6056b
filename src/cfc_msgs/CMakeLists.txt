cmake_minimum_required(VERSION 3.16)
project(cfc_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/VehicleCommand.msg"
  "msg/VehicleState.msg"
  "msg/EdgeForce.msg"
  "msg/FormationForce.msg"
  "msg/EdgeState.msg"
  "msg/FormationEnergy.msg"
  "msg/LeaderProgress.msg"
  "msg/StepAck.msg"
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

# The ROS 2 wheels from PyPI export CMake targets whose include folders name the machine
# they were built on (/opt/python/cp311-cp311/...). CMake refuses an imported target
# whose include folder does not exist, so drop those entries here, inside this package,
# instead of creating them on the build machine. Our own Python extension still gets the
# real include folders from FindPython3. Properties are read at generate time, so this
# filter sees every imported target that the calls above brought in.
get_directory_property(_cfc_imported_targets IMPORTED_TARGETS)
foreach(_target IN LISTS _cfc_imported_targets)
  get_target_property(_includes ${_target} INTERFACE_INCLUDE_DIRECTORIES)
  if(_includes)
    set(_existing "")
    foreach(_dir IN LISTS _includes)
      if(_dir MATCHES "^\\$<" OR EXISTS "${_dir}")
        list(APPEND _existing "${_dir}")
      endif()
    endforeach()
    set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_existing}")
  endif()
endforeach()
