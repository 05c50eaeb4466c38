<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dart_trainer</name>
  <version>0.1.0</version>
  <description>DART trainer: DART noise estimation, CNN policy training and bag replay.</description>
  <maintainer email="maintainers@dart-teleop.dev">DART teleop maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>dart_teleop</exec_depend>
  <exec_depend>dart_interface</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-rosbags</exec_depend>
  <exec_depend>python3-pyarrow</exec_depend>
  <exec_depend>python3-av</exec_depend>
  <exec_depend>python3-h5py</exec_depend>
  <!-- message packages of the recorded topics, which replay publishes -->
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>


  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
