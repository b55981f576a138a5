# Injected with -DCMAKE_PROJECT_INCLUDE by culvert_vision.ros2.build_interfaces (never by a
# colcon build on a ROS installation, which does not need it).
#
# The ROS 2 wheels on PyPI export CMake targets whose include paths name the machine they were
# built on (/opt/python/cp311-cp311/...). At the end of the package's CMakeLists, point those at
# this interpreter's Python and NumPy headers, in this build only, instead of editing the
# installed wheels.
function(_cv_fix_wheel_includes)
  find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)
  get_property(_cv_imported DIRECTORY "${CMAKE_SOURCE_DIR}" PROPERTY IMPORTED_TARGETS)
  foreach(_cv_target IN LISTS _cv_imported)
    get_target_property(_cv_dirs ${_cv_target} INTERFACE_INCLUDE_DIRECTORIES)
    if(_cv_dirs)
      set(_cv_fixed "")
      foreach(_cv_dir IN LISTS _cv_dirs)
        if(_cv_dir MATCHES "^/opt/python/.*/numpy/")
          list(APPEND _cv_fixed ${Python3_NumPy_INCLUDE_DIRS})
        elseif(_cv_dir MATCHES "^/opt/python/.*/include/python")
          list(APPEND _cv_fixed ${Python3_INCLUDE_DIRS})
        else()
          list(APPEND _cv_fixed "${_cv_dir}")
        endif()
      endforeach()
      set_target_properties(${_cv_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_cv_fixed}")
    endif()
  endforeach()
endfunction()
cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL _cv_fix_wheel_includes)
