cmake_minimum_required(VERSION 3.8)
project(truss_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

# The PyPI wheels of ROS 2 Jazzy export, in their imported <pkg>__rosidl_generator_py targets, the
# Python include directory of the container they were built in (/opt/python/cp311-cp311/...).
# CMake refuses a non-existent INTERFACE_INCLUDE_DIRECTORIES entry at generate time, so replace every
# entry that does not exist on this machine by this interpreter's include directory. On a standard
# /opt/ros/jazzy install the paths exist and nothing changes.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development)
foreach(_dep builtin_interfaces std_msgs geometry_msgs service_msgs)
  set(_target "${_dep}::${_dep}__rosidl_generator_py")
  if(TARGET ${_target})
    get_target_property(_incs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
    if(_incs)
      set(_fixed "")
      foreach(_inc IN LISTS _incs)
        if(NOT _inc MATCHES "^\\$<" AND NOT EXISTS "${_inc}")
          message(STATUS "truss_msgs: ${_target}: replacing missing include dir ${_inc} by ${Python3_INCLUDE_DIRS}")
          list(APPEND _fixed ${Python3_INCLUDE_DIRS})
        else()
          list(APPEND _fixed "${_inc}")
        endif()
      endforeach()
      list(REMOVE_DUPLICATES _fixed)
      set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_fixed}")
    endif()
  endif()
endforeach()

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/AdmmExchange.msg"
  "msg/GaitSchedule.msg"
  "msg/ModuleMeasurement.msg"
  "msg/ModuleStatus.msg"
  "msg/MotorCommand.msg"
  "msg/TaskCommand.msg"
  "msg/TipEvent.msg"
  "msg/TrussState.msg"
  "msg/VertexMeasurement.msg"
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
