<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>truss_planner</name>
  <version>0.1.0</version>
  <description>Greedy one-step planner, gait primitive optimiser, triangular-grid A*, planner node.</description>
  <maintainer email="dev@trussbot.invalid">trussbot developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>truss_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>truss_kinematics</exec_depend>
  <exec_depend>truss_util</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
