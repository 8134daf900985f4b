"""Launch bihap_device/device_bridge with its parameters from config/device_bridge.yaml.

    ros2 launch bihap_device device_bridge.launch.py [use_sim_time:=true] url:=... [key_file:=...]

e.g. the paper's Wi-Fi cube: ``url:=socket://192.168.4.1:5760 key_file:=$HOME/.config/bihap/device.key``.

(The embedded route without a ROS install runs the same executable with
``./bihap run bihap_device device_bridge --ros-args --params-file bihap_device/config/device_bridge.yaml``.)
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description() -> LaunchDescription:
    config = os.path.join(get_package_share_directory('bihap_device'), 'config', 'device_bridge.yaml')
    use_sim_time = ParameterValue(LaunchConfiguration('use_sim_time'), value_type=bool)
    return LaunchDescription([
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='follow /clock (simulation time)'),
        DeclareLaunchArgument('url', default_value='/tmp/bihap_device', description='device link (serial port, socket://HOST:PORT, pty)'),
        DeclareLaunchArgument('key_file', default_value='',
                              description="the device's provisioned key ('' = none: refused for a non-loopback TCP link)"),
        Node(
            package='bihap_device',
            executable='device_bridge',
            name='device_bridge',
            parameters=[config, {'use_sim_time': use_sim_time,
                                 'url': ParameterValue(LaunchConfiguration('url'), value_type=str),
                                 'key_file': ParameterValue(LaunchConfiguration('key_file'), value_type=str)}],
            output='screen',
            emulate_tty=True,
        ),
    ])
