"""Launch bihap_eval/operator_station with its parameters from config/operator_station.yaml.

    ros2 launch bihap_eval operator_station.launch.py [use_sim_time:=true]

(The embedded route without a ROS install runs the same executable with
``./bihap run bihap_eval operator_station --ros-args --params-file bihap_eval/config/operator_station.yaml``;
the whole graph with the station: ``station.launch.py`` or ``./bihap station``.)
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description() -> LaunchDescription:
    config = os.path.join(get_package_share_directory('bihap_eval'), 'config', 'operator_station.yaml')
    use_sim_time = ParameterValue(LaunchConfiguration('use_sim_time'), value_type=bool)
    return LaunchDescription([
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='follow /clock (simulation time)'),
        Node(
            package='bihap_eval',
            executable='operator_station',
            name='operator_station',
            parameters=[config, {'use_sim_time': use_sim_time}],
            output='screen',
            emulate_tty=True,
        ),
    ])
