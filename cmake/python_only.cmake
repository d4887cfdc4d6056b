# With -DCFC_PYTHON_ONLY=ON (scripts/setup sets it), rosidl_generate_interfaces generates
# only what rclpy uses: the C structures, the C type supports (Fast DDS and
# introspection, which rmw_fastrtps_cpp takes for a Python message) and the Python
# module. The C++ headers and the three C++ type supports (30 of the 156 build steps of
# cfc_msgs, and the costliest: Fast CDR's templates) are left out: 37 s -> 22 s here.
# A colcon build of the workspace leaves the option off and builds everything, as
# rosidl_default_generators asks. Include after the find_package calls, which register
# each generator as an extension, and before rosidl_generate_interfaces, which runs them.
option(CFC_PYTHON_ONLY "generate the interfaces for rclpy only (no C++)" OFF)
if(CFC_PYTHON_ONLY)
  set(_cfc_kept "")
  foreach(_cfc_extension IN LISTS AMENT_EXTENSIONS_rosidl_generate_idl_interfaces)
    # Each entry is "<package>:<file>"; the C++ generators are the *_cpp packages.
    if(NOT _cfc_extension MATCHES "^[a-z_]+_cpp:")
      list(APPEND _cfc_kept "${_cfc_extension}")
    endif()
  endforeach()
  set(AMENT_EXTENSIONS_rosidl_generate_idl_interfaces "${_cfc_kept}")
endif()

# And, after rosidl_generate_interfaces: each type support and the Python extension's
# sources compiled as one translation unit per target (CMake's unity build), so that the
# headers they share (Fast CDR's above all) are compiled once per target, not once per
# message. For rclpy only: cfc_msgs 34 s -> 18 s of CPU, 26 s -> 15 s of wall here. In
# the full build (colcon's) the three C++ type supports too. The C structures' sources
# (rosidl_generator_c) are left as they are: each message's type description defines
# static names of its own that another's would clash with.
function(cfc_python_only_unity_build)
  set(_cfc_targets rosidl_typesupport_fastrtps_c rosidl_typesupport_introspection_c
                   rosidl_typesupport_c rosidl_generator_py)
  if(NOT CFC_PYTHON_ONLY)
    list(APPEND _cfc_targets rosidl_typesupport_cpp rosidl_typesupport_fastrtps_cpp)
  endif()
  foreach(_cfc_target IN LISTS _cfc_targets)
    if(TARGET ${PROJECT_NAME}__${_cfc_target})
      set_target_properties(${PROJECT_NAME}__${_cfc_target} PROPERTIES
                            UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE 0)
      if(_cfc_target STREQUAL "rosidl_typesupport_fastrtps_cpp"
         AND CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
        # Each message's file declares its fields' serializers again: one unit, no news.
        target_compile_options(${PROJECT_NAME}__${_cfc_target} PRIVATE -Wno-redundant-decls)
      endif()
    endif()
  endforeach()
endfunction()
