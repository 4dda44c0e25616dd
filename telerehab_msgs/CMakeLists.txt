cmake_minimum_required(VERSION 3.8)
project(telerehab_msgs)

if(CMAKE_COMPILER_IS_GNUCXX OR CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  add_compile_options(-Wall -Wextra -Wpedantic)
endif()

# Python first, so that the interpreter, headers and NumPy of *this* machine
# (or of the venv given with -DPython3_EXECUTABLE=...) are the ones used.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)

# Workaround for the ROS 2 PyPI wheels (ros-python-wheels): their exported
# <dep>::<dep>__rosidl_generator_py targets carry the include directories of
# the machine that built the wheels (/opt/python/cp311-cp311/...), which CMake
# rejects as non-existent paths. Point them at the local Python and NumPy
# headers. Only existing targets are touched, and only when one of their
# include directories does not exist, so a regular ROS 2 install (colcon on
# /opt/ros/jazzy) builds this file unchanged.
function(telerehab_fix_rosidl_generator_py_includes dep)
  set(_target "${dep}::${dep}__rosidl_generator_py")
  if(TARGET ${_target})
    get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
    set(_broken FALSE)
    if(_dirs)
      foreach(_dir IN LISTS _dirs)
        if(NOT _dir MATCHES "^\\$<" AND NOT EXISTS "${_dir}")
          set(_broken TRUE)
        endif()
      endforeach()
    endif()
    if(_broken)
      message(STATUS "telerehab_msgs: resetting include directories of ${_target}")
      set_target_properties(${_target} PROPERTIES
        INTERFACE_INCLUDE_DIRECTORIES "${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
    endif()
  endif()
endfunction()

set(telerehab_msgs_DEPENDENCIES std_msgs builtin_interfaces)
foreach(_dep IN LISTS telerehab_msgs_DEPENDENCIES)
  find_package(${_dep} REQUIRED)
endforeach()
# find_package(std_msgs) also brings in its own dependencies; fix every
# interface package that is known by now (targets that do not exist are skipped).
set(_telerehab_fix_deps ${telerehab_msgs_DEPENDENCIES})
foreach(_dep IN LISTS telerehab_msgs_DEPENDENCIES)
  list(APPEND _telerehab_fix_deps ${${_dep}_RECURSIVE_DEPENDENCIES})
endforeach()
list(REMOVE_DUPLICATES _telerehab_fix_deps)
foreach(_dep IN LISTS _telerehab_fix_deps)
  telerehab_fix_rosidl_generator_py_includes(${_dep})
endforeach()

file(GLOB _msg_files RELATIVE "${CMAKE_CURRENT_SOURCE_DIR}" CONFIGURE_DEPENDS
  "${CMAKE_CURRENT_SOURCE_DIR}/msg/*.msg")
list(SORT _msg_files)

rosidl_generate_interfaces(${PROJECT_NAME}
  ${_msg_files}
  DEPENDENCIES ${telerehab_msgs_DEPENDENCIES}
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
