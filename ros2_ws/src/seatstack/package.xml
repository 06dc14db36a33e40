<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>seatstack</name>
  <version>0.1.0</version>
  <description>Bringup of the active seat stack: the seatstack CLI, the process launcher and lifecycle bring-up, the parameter file, the ros2 launch file, the live status, the benchmark and the soak.</description>
  <maintainer email="seatstack@example.org">seatstack maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>seat_common</exec_depend>
  <exec_depend>seat_sim</exec_depend>
  <exec_depend>road_profile</exec_depend>
  <exec_depend>seat_control</exec_depend>
  <exec_depend>seat_hardware</exec_depend>
  <exec_depend>seat_canopen</exec_depend>
  <exec_depend>seat_study</exec_depend>
  <exec_depend>seat_analysis</exec_depend>
  <exec_depend>seat_telemetry</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-psutil</exec_depend>
  <exec_depend>python3-rich</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-websockets</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
