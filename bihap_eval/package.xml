<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>bihap_eval</name>
  <version>0.1.0</version>
  <description>
    Evaluation: reference goal generators, simulated operator, telemanipulation game, rosbag2 (MCAP) record and replay, metrics (RMSE, latency, overshoot, rise time, fit count), reports, and the bihap command line.
  </description>
  <maintainer email="bihap@example.org">Bi-Hap maintainers</maintainer>
  <license>Apache-2.0</license>

  <depend>rclpy</depend>
  <depend>std_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>sensor_msgs</depend>
  <depend>rosgraph_msgs</depend>
  <depend>diagnostic_msgs</depend>
  <depend>std_srvs</depend>
  <depend>bihap_msgs</depend>  <!-- also installs bihap_common (node helpers, angles) -->
  <!-- the evaluation composes the other packages; none of them depends on bihap_eval -->
  <exec_depend>bihap_sim</exec_depend>
  <exec_depend>bihap_policy</exec_depend>
  <exec_depend>bihap_device</exec_depend>
  <exec_depend>bihap_feedback</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-aiohttp</exec_depend>  <!-- the operator station's HTTP + WebSocket server -->
  <!-- From pip (no rosdep key, or a version the distro does not ship):
       rosbags, mcap, mcap-ros2-support, statsmodels
       (see requirements.in and the README "Full ROS 2 installs" section) -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-selenium</test_depend>  <!-- the station's browser test (with chromium, chromium-driver) -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
