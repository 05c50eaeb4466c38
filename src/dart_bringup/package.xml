<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dart_bringup</name>
  <version>0.1.0</version>
  <description>Launching DART teleop graphs as a package: the process launcher, the shared driver and probes, graph descriptions, protocol configs (YAML) and the collect / experiment / report / screen entry points.</description>
  <maintainer email="maintainers@dart-teleop.dev">DART teleop maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>dart_interface</exec_depend>
  <exec_depend>dart_teleop</exec_depend>
  <exec_depend>dart_trainer</exec_depend>
  <exec_depend>hsr_sim</exec_depend>
  <exec_depend>dart_locomotion</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
