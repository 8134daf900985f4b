"""Bi-Hap with the live device: bridge to the real cube, policy, sim, feedback, game, recorder.

    ros2 launch bihap_eval bihap_live.launch.py url:=socket://192.168.4.1:3333 \
        [scene:=discrete] [checkpoint:=/path/policy.pt] [bag:=/path/new_bag]

``url`` is anything ``serial.serial_for_url`` opens: /dev/ttyUSB0, socket://HOST:PORT
(Wi-Fi TCP), a pty. No emulator and no simulated operator: a person holds the device.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        DeclareLaunchArgument('url', default_value='/dev/ttyUSB0', description='device link (serial_for_url)'),
        DeclareLaunchArgument('scene', default_value='discrete', description='discrete | continuous'),
        DeclareLaunchArgument('checkpoint', default_value='', description="policy file; '' = shipped policy"),
        DeclareLaunchArgument('bag', default_value='', description="bag directory; '' = bihap_<date>-<time>"),
        Node(package='bihap_eval', executable='recorder', name='recorder', output='screen',
             parameters=[{'output': LaunchConfiguration('bag'), 'poll_period': 0.1}]),
        Node(package='bihap_device', executable='device_bridge', name='device_bridge', output='screen',
             parameters=[{'url': LaunchConfiguration('url')}]),
        Node(package='bihap_sim', executable='sim_node', name='sim_node', output='screen',
             parameters=[{'mode': 'realtime', 'initial_yaw': 0.0}]),
        Node(package='bihap_policy', executable='policy_node', name='policy_node', output='screen',
             parameters=[{'checkpoint': LaunchConfiguration('checkpoint')}]),
        Node(package='bihap_feedback', executable='feedback_node', name='feedback_node', output='screen'),
        Node(package='bihap_eval', executable='game', name='game', output='screen',
             parameters=[{'scene': LaunchConfiguration('scene')}]),
    ])
