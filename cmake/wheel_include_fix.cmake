# The ROS 2 wheels from PyPI export CMake targets whose include folders name the machine
# they were built on (/opt/python/cp311-cp311/...). CMake refuses an imported target
# whose include folder does not exist, so drop those entries here, inside the package being built,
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
