<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>seat_analysis</name>
  <version>0.1.0</version>
  <description>Replay analysis of recorded seat-stack bags, no ROS: ISO 2631-1 metrics from the raw accelerometer, loop timing, the plant's record re-simulated, figures, reports, and a fleet's daily exposure A(8).</description>
  <maintainer email="seatstack@example.org">seatstack maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>seat_common</exec_depend>
  <exec_depend>seat_sim</exec_depend>
  <exec_depend>seat_control</exec_depend>
  <exec_depend>seat_study</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <exec_depend>python3-lz4</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
