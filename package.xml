<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rps_calib</name>
  <version>0.1.0</version>
  <description>
    Machine-side kinematic calibration of a hybrid 5-DOF HIFU machine (a 3-RPS parallel
    mechanism under an X-Y table): core library, ROS 2 nodes (driver, kinematics service,
    recorder, calibration action server, controller, replay) and the rps-calib command line.
  </description>
  <maintainer email="rps-calib@example.com">rps_calib maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rps_calib_msgs</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-click</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- mcap, mcap-ros2-support and rosbags have no rosdep keys: pip install them. -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-flake8</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
