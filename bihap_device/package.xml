<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>bihap_device</name>
  <version>0.1.0</version>
  <description>
    Haptic cube device: binary wire protocol (COBS + CRC-16), serial/TCP transports, device bridge node (IMU, end-effect target, torque/vibration commands) and a device emulator with flywheel physics.
  </description>
  <maintainer email="bihap@example.org">Bi-Hap maintainers</maintainer>
  <license>Apache-2.0</license>

  <depend>rclpy</depend>
  <depend>std_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>sensor_msgs</depend>
  <depend>diagnostic_msgs</depend>
  <depend>std_srvs</depend>
  <depend>bihap_msgs</depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <!-- From pip (no rosdep key, or a version the distro does not ship):
       cobs, google-crc32c (crc: tests only)
       (see requirements.in and the README "Full ROS 2 installs" section) -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
