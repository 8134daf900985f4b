"""Launch bihap_eval/recorder with its parameters from config/recorder.yaml.

    ros2 launch bihap_eval recorder.launch.py [use_sim_time:=true] output:=...

(The embedded route without a ROS install runs the same executable with
``./bihap run bihap_eval recorder --ros-args --params-file bihap_eval/config/recorder.yaml``.)
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description() -> LaunchDescription:
    config = os.path.join(get_package_share_directory('bihap_eval'), 'config', 'recorder.yaml')
    use_sim_time = ParameterValue(LaunchConfiguration('use_sim_time'), value_type=bool)
    return LaunchDescription([
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='follow /clock (simulation time)'),
        DeclareLaunchArgument('output', default_value='', description='bag directory to create'),
        Node(
            package='bihap_eval',
            executable='recorder',
            name='recorder',
            parameters=[config, {'use_sim_time': use_sim_time, 'output': ParameterValue(LaunchConfiguration('output'), value_type=str)}],
            output='screen',
            emulate_tty=True,
        ),
    ])
