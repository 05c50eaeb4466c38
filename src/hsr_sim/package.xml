<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hsr_sim</name>
  <version>0.1.0</version>
  <description>A MuJoCo simulated Toyota HSR grasping in clutter, its sim node and an algorithmic expert.</description>
  <maintainer email="maintainers@dart-teleop.dev">DART teleop maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>dart_interface</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-mujoco</exec_depend>
  <exec_depend>python3-numpy</exec_depend>


  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
