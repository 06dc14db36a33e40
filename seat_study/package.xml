<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>seat_study</name>
  <version>0.1.0</version>
  <description>The offline side of the seat stack, no ROS: the offline engine (the same core as the nodes), the paper's study (figures 3-14), the controller comparison, the Monte Carlo study, the road-level and estimation studies, and the job backend (serial, local cores, a Dask cluster).</description>
  <maintainer email="seatstack@example.org">seatstack maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>seat_common</exec_depend>
  <exec_depend>seat_sim</exec_depend>
  <exec_depend>road_profile</exec_depend>
  <exec_depend>seat_control</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-distributed-pip</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
