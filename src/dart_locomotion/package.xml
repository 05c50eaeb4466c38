<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dart_locomotion</name>
  <version>0.1.0</version>
  <description>The paper's MuJoCo locomotion experiment (Sec. 5.1): ARS supervisors, and Behavior Cloning, DAgger, DAgger-B, isotropic noise and DART over Gymnasium environments, ROS-free, with the project's noise models and DART estimates.</description>
  <maintainer email="maintainers@dart-teleop.dev">DART teleop maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>dart_interface</exec_depend>
  <exec_depend>dart_teleop</exec_depend>
  <exec_depend>dart_trainer</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
