<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>bihap_policy</name>
  <version>0.1.0</version>
  <description>
    DDPG + HER training (PyTorch) for in-hand cube rotation, policy checkpoints, and the policy node that answers each hand observation with an actuator command.
  </description>
  <maintainer email="bihap@example.org">Bi-Hap maintainers</maintainer>
  <license>Apache-2.0</license>

  <depend>rclpy</depend>
  <depend>std_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>diagnostic_msgs</depend>
  <depend>bihap_msgs</depend>
  <exec_depend>bihap_sim</exec_depend>  <!-- the environment, HandSim, goals -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- From pip (no rosdep key, or a version the distro does not ship):
       torch, mujoco<3.12, gymnasium-robotics==1.4.2, tqdm;
       stable-baselines3 and sb3-contrib for the library learner (scripts/train_sb3.py, sb3_inputs.py)
       (see requirements.in and the README "Full ROS 2 installs" section) -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
