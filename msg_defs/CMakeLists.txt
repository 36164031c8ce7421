cmake_minimum_required(VERSION 3.8)
project(rps_calib_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/KinematicParameters.msg"
  "msg/Measurement.msg"
  "srv/ApplyParameters.srv"
  "srv/ForwardKinematics.srv"
  "srv/GetParameterHistory.srv"
  "srv/InverseKinematics.srv"
  "srv/RollbackParameters.srv"
  "srv/StartRecording.srv"
  "action/AcceptanceTest.action"
  "action/AutoCalibrate.action"
  "action/Calibrate.action"
  "action/CollectMeasurements.action"
  "action/MoveActuators.action"
  "action/Align.action"
  "action/MoveFocus.action"
  "action/Probe.action"
  "action/Qualify.action"
  DEPENDENCIES builtin_interfaces geometry_msgs std_msgs
)

# ROS 2 from the PyPI `ros-jazzy-*` wheels: their exported CMake targets (for example
# service_msgs::service_msgs__rosidl_generator_py) list include directories of the machine
# that built the wheels, /opt/python/<tag>/include/python3.X and
# /opt/python/<tag>/lib/python3.X/site-packages/numpy/_core/include, which do not exist
# here; CMake's generate step rejects imported targets with missing include directories.
# Rewrite such entries to this interpreter's real Python and NumPy include directories.
# Only entries that do not exist and name a Python or NumPy include directory are touched,
# so on a normal ROS install (all paths exist) this does nothing.
function(rps_calib_msgs_fix_python_include_dirs)
  get_property(_targets DIRECTORY "${CMAKE_CURRENT_SOURCE_DIR}" PROPERTY IMPORTED_TARGETS)
  foreach(_target IN LISTS _targets)
    get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT _dirs)
      continue()
    endif()
    set(_fixed "")
    set(_changed FALSE)
    foreach(_dir IN LISTS _dirs)
      if(EXISTS "${_dir}" OR NOT IS_ABSOLUTE "${_dir}")
        list(APPEND _fixed "${_dir}")
      elseif(_dir MATCHES "/numpy/(_core/)?include$")
        if(NOT Python3_NumPy_INCLUDE_DIRS)
          find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)
        endif()
        list(APPEND _fixed ${Python3_NumPy_INCLUDE_DIRS})
        set(_changed TRUE)
      elseif(_dir MATCHES "/include/python3\\.[0-9]+$")
        if(NOT Python3_INCLUDE_DIRS)
          find_package(Python3 REQUIRED COMPONENTS Interpreter Development)
        endif()
        list(APPEND _fixed ${Python3_INCLUDE_DIRS})
        set(_changed TRUE)
      else()
        list(APPEND _fixed "${_dir}")
      endif()
    endforeach()
    if(_changed)
      list(REMOVE_DUPLICATES _fixed)
      set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_fixed}")
      message(STATUS "Replaced missing Python/NumPy include directories of ${_target}")
    endif()
  endforeach()
endfunction()
# Deferred to the end of this directory so that the targets imported by every call below
# (rosidl, ament_package) are covered.
cmake_language(DEFER CALL rps_calib_msgs_fix_python_include_dirs)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
