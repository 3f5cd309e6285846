<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ctr_description</name>
  <version>0.1.0</version>
  <description>Robot descriptions of concentric tube robots (tube sets, joint limits, hardware calibration), their validated loader, joint-space constraints, and the launch/config files of the stack.</description>
  <maintainer email="ctr-stack@example.org">CTR stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numba</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
