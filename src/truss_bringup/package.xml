<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>truss_bringup</name>
  <version>0.1.0</version>
  <description>System tools: demo, collective bring-up, recorder and bag I/O, analysis, Rerun.</description>
  <maintainer email="dev@trussbot.invalid">trussbot developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>truss_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>truss_util</exec_depend>
  <exec_depend>truss_kinematics</exec_depend>
  <exec_depend>truss_sim</exec_depend>
  <exec_depend>roller_node</exec_depend>
  <exec_depend>admm_node</exec_depend>
  <exec_depend>truss_planner</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
