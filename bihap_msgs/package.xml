<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>bihap_msgs</name>
  <version>0.1.0</version>
  <description>
    Interfaces of Bi-Hap, a bi-directional haptic in-hand telemanipulation system:
    hand observation/command, feedback command/state, device state, game score,
    task-state constants and the simulator reset service. SI units on every field.
    Also installs bihap_common, the Python helpers every node uses.
  </description>
  <maintainer email="bihap@example.org">Bi-Hap maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <buildtool_depend>ament_cmake_python</buildtool_depend>

  <depend>builtin_interfaces</depend>
  <depend>std_msgs</depend>
  <depend>geometry_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>
  <!-- bihap_common (Python helpers of the nodes) -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
