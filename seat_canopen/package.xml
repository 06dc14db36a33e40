<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>seat_canopen</name>
  <version>0.1.0</version>
  <description>Any CiA 402 servo drive behind the simulator's topics: a CANopen driver node on python-canopen and python-can, an emulated drive on canopen.LocalNode with the seat's plant, and a TCP hub that stands in for the CAN wire (with a fault injector and the bus log).</description>
  <maintainer email="seatstack@example.org">seatstack maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>seat_common</exec_depend>
  <exec_depend>seat_sim</exec_depend>
  <exec_depend>road_profile</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-can-pip</exec_depend>
  <exec_depend>python3-canopen-pip</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
