<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>seat_telemetry</name>
  <version>0.1.0</version>
  <description>The seat stack's data out of the graph: the crash-safe rosbag2 MCAP recorder node and the read-only Foxglove WebSocket bridge node.</description>
  <maintainer email="seatstack@example.org">seatstack maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>seat_common</exec_depend>
  <exec_depend>python3-foxglove-sdk-pip</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
