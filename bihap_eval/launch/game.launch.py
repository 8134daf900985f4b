"""Launch bihap_eval/game with its parameters from config/game.yaml.

    ros2 launch bihap_eval game.launch.py [use_sim_time:=true]

(The embedded route without a ROS install runs the same executable with
``./bihap run bihap_eval game --ros-args --params-file bihap_eval/config/game.yaml``.)
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description() -> LaunchDescription:
    config = os.path.join(get_package_share_directory('bihap_eval'), 'config', 'game.yaml')
    use_sim_time = ParameterValue(LaunchConfiguration('use_sim_time'), value_type=bool)
    return LaunchDescription([
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='follow /clock (simulation time)'),
        Node(
            package='bihap_eval',
            executable='game',
            name='game',
            parameters=[config, {'use_sim_time': use_sim_time}],
            output='screen',
            emulate_tty=True,
        ),
    ])
