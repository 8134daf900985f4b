"""Launch the tethered "stock parts" configuration: one device_bridge, two links, a GY-95T on
imu_url and a stock SimpleFOC board on motor_url (transport 'stock'), its other parameters from
config/device_bridge.yaml.

    ros2 launch bihap_device stock_parts.launch.py imu_url:=/dev/ttyUSB0 motor_url:=/dev/ttyACM0

Against the emulated parts (no ROS in the emulator; it prints the two ptys)::

    ./bihap python -m bihap_device.stock_emulator --gy95t-link /tmp/bihap_imu --simplefoc-link /tmp/bihap_foc
    ros2 launch bihap_device stock_parts.launch.py imu_url:=/tmp/bihap_imu motor_url:=/tmp/bihap_foc

(The embedded route without a ROS install: ``./bihap run bihap_device device_bridge --ros-args
--params-file bihap_device/config/device_bridge.yaml -p transport:=stock -p imu_url:=... -p motor_url:=...``.)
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
        DeclareLaunchArgument('imu_url', default_value='/dev/ttyUSB0', description="the GY-95T's serial port (USB-UART, 115200 baud)"),
        DeclareLaunchArgument('motor_url', default_value='/dev/ttyACM0', description="the SimpleFOC board's serial port (115200 baud)"),
        Node(
            package='bihap_device',
            executable='device_bridge',
            name='device_bridge',
            parameters=[config, {'use_sim_time': use_sim_time, 'transport': 'stock',
                                 'imu_url': ParameterValue(LaunchConfiguration('imu_url'), value_type=str),
                                 'motor_url': ParameterValue(LaunchConfiguration('motor_url'), value_type=str)}],
            output='screen',
            emulate_tty=True,
        ),
    ])
