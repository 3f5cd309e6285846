<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ctr_teleop</name>
  <version>0.1.0</version>
  <description>Teleoperation input nodes, clutch/scaling/workspace mapping, scripted target paths and session recording for concentric tube robots.</description>
  <maintainer email="ctr-stack@example.org">CTR stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ctr_description</exec_depend>
  <exec_depend>ctr_sim</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <!-- pip-only: rosbags (bag I/O), mcap -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
