<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>seat_sim</name>
  <version>0.1.0</version>
  <description>3-DOF quarter-bus + actuated seat plant (Sekulic), exact ZOH discretisation, and the 1 kHz hardware-stand-in simulator node.</description>
  <maintainer email="seatstack@example.org">seatstack maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>seat_common</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
