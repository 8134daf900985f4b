"""The whole Bi-Hap closed loop with the emulated device held by a simulated operator.

    ros2 launch bihap_eval bihap_emulated.launch.py [subject:=A] [scene:=discrete] \
        [feedback:=true] [checkpoint:=/path/policy.pt] [bag:=/path/new_bag]

Real time (wall clock): simulated_operator -> device_emulator (pty /tmp/bihap_device_emulated)
-> device_bridge -> /bihap/end_effect_target -> policy_node -> sim_node -> /bihap/object/pose
-> game (+ feedback_node -> /bihap/feedback/command -> bridge -> emulator torque -> operator),
recorded by the recorder. Every number it produces comes from a simulated operator.
(The embedded route without a ROS install: ``./bihap demo``.)
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description() -> LaunchDescription:
    link = '/tmp/bihap_device_emulated'
    feedback = ParameterValue(LaunchConfiguration('feedback'), value_type=bool)
    return LaunchDescription([
        DeclareLaunchArgument('subject', default_value='A', description='simulated subject A-E'),
        DeclareLaunchArgument('scene', default_value='discrete', description='discrete | continuous'),
        DeclareLaunchArgument('feedback', default_value='true', description='operator feels torque/vibration'),
        DeclareLaunchArgument('checkpoint', default_value='', description="policy file; '' = shipped policy"),
        DeclareLaunchArgument('bag', default_value='', description="bag directory; '' = bihap_<date>-<time>"),
        Node(package='bihap_eval', executable='recorder', name='recorder', output='screen',
             parameters=[{'output': LaunchConfiguration('bag'), 'poll_period': 0.1}]),
        Node(package='bihap_device', executable='device_emulator', name='device_emulator', output='screen',
             parameters=[{'transport': 'pty', 'pty_link': link, 'clock': 'realtime'}]),
        Node(package='bihap_device', executable='device_bridge', name='device_bridge', output='screen',
             parameters=[{'url': link}]),
        Node(package='bihap_sim', executable='sim_node', name='sim_node', output='screen',
             parameters=[{'mode': 'realtime', 'initial_yaw': 0.0}]),
        Node(package='bihap_policy', executable='policy_node', name='policy_node', output='screen',
             parameters=[{'checkpoint': LaunchConfiguration('checkpoint')}]),
        Node(package='bihap_feedback', executable='feedback_node', name='feedback_node', output='screen'),
        Node(package='bihap_eval', executable='game', name='game', output='screen',
             parameters=[{'scene': LaunchConfiguration('scene')}]),
        Node(package='bihap_eval', executable='simulated_operator', name='simulated_operator', output='screen',
             parameters=[{'subject': LaunchConfiguration('subject'), 'feedback_enabled': feedback,
                          'clock': 'realtime'}]),
    ])
