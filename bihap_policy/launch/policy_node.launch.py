"""Launch bihap_policy/policy_node with its parameters from config/policy_node.yaml.

    ros2 launch bihap_policy policy_node.launch.py [use_sim_time:=true] checkpoint:=...

(The embedded route without a ROS install runs the same executable with
``./bihap run bihap_policy policy_node --ros-args --params-file bihap_policy/config/policy_node.yaml``.)

"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description() -> LaunchDescription:
    config = os.path.join(get_package_share_directory('bihap_policy'), 'config', 'policy_node.yaml')
    use_sim_time = ParameterValue(LaunchConfiguration('use_sim_time'), value_type=bool)
    return LaunchDescription([
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='follow /clock (simulation time)'),
        DeclareLaunchArgument('checkpoint', default_value='', description='policy checkpoint file'),
        Node(
            package='bihap_policy',
            executable='policy_node',
            name='policy_node',
            parameters=[config, {'use_sim_time': use_sim_time, 'checkpoint': ParameterValue(LaunchConfiguration('checkpoint'), value_type=str)}],
            output='screen',
            emulate_tty=True,
        ),
    ])
