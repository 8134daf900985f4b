"""The operator station with the whole graph: a person plays the paper's game in a browser.

    ros2 launch bihap_eval station.launch.py [device:=none|emulated|serial] [url:=/dev/ttyUSB0] \
        [port:=8765] [checkpoint:=/path/policy.pt] [subject:=S01] [condition:=on] [scene:=discrete] \
        [trials:=5] [study_dir:=out/station]

Real time (wall clock): sim_node (MuJoCo hand), policy_node, feedback_node, game and
operator_station (http://127.0.0.1:PORT/). ``device:=none``: the page is the operator's
device (mouse, keys, gamepad -> /bihap/end_effect_target). ``device:=emulated``: the
device emulator (pty) + bridge publish EF_t; the page turns the emulated device's hand.
``device:=serial``: the bridge to the real cube at ``url`` publishes EF_t; the page only
displays. (The embedded route without a ROS install: ``./bihap station [--device ...]``.)
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description() -> LaunchDescription:
    link = '/tmp/bihap_station_device'
    device = LaunchConfiguration('device')
    emulated = IfCondition(PythonExpression(["'", device, "' == 'emulated'"]))
    serial = IfCondition(PythonExpression(["'", device, "' == 'serial'"]))
    hand_topic = PythonExpression(["'/bihap/operator/hand_yaw' if '", device, "' == 'emulated' else ''"])
    port = ParameterValue(LaunchConfiguration('port'), value_type=int)
    trials = ParameterValue(LaunchConfiguration('trials'), value_type=int)

    def text(name):   # a string parameter as typed ('on' would otherwise be read as YAML's true)
        return ParameterValue(LaunchConfiguration(name), value_type=str)

    return LaunchDescription([
        DeclareLaunchArgument('device', default_value='none', description='none | emulated | serial'),
        DeclareLaunchArgument('url', default_value='/dev/ttyUSB0', description='device=serial: serial_for_url link'),
        DeclareLaunchArgument('port', default_value='8765', description='the station page: http://127.0.0.1:PORT/'),
        DeclareLaunchArgument('checkpoint', default_value='', description="policy file; '' = shipped policy"),
        DeclareLaunchArgument('subject', default_value='S01', description='study: subject id'),
        DeclareLaunchArgument('condition', default_value='on', description='study: feedback on | off'),
        DeclareLaunchArgument('scene', default_value='discrete', description='study: discrete | continuous'),
        DeclareLaunchArgument('trials', default_value='5', description='study: trials per session'),
        DeclareLaunchArgument('study_dir', default_value='out/station', description='study: trial bags folder'),
        Node(package='bihap_sim', executable='sim_node', name='sim_node', output='screen',
             parameters=[{'mode': 'realtime', 'initial_yaw': 0.0, 'reset_on_drop': True}]),
        Node(package='bihap_policy', executable='policy_node', name='policy_node', output='screen',
             parameters=[{'checkpoint': text('checkpoint'), 'torch_threads': 1}]),
        Node(package='bihap_feedback', executable='feedback_node', name='feedback_node', output='screen'),
        Node(package='bihap_eval', executable='game', name='game', output='screen',
             parameters=[{'scene': text('scene')}]),
        Node(package='bihap_device', executable='device_emulator', name='device_emulator', output='screen',
             condition=emulated, parameters=[{'transport': 'pty', 'pty_link': link, 'clock': 'realtime'}]),
        Node(package='bihap_device', executable='device_bridge', name='device_bridge', output='screen',
             condition=emulated, parameters=[{'url': link}]),
        Node(package='bihap_device', executable='device_bridge', name='device_bridge', output='screen',
             condition=serial, parameters=[{'url': LaunchConfiguration('url')}]),
        Node(package='bihap_eval', executable='operator_station', name='operator_station', output='screen',
             parameters=[{'port': port, 'hand_topic': ParameterValue(hand_topic, value_type=str),
                          'subject': text('subject'), 'condition': text('condition'), 'scene': text('scene'),
                          'trials': trials, 'study_dir': text('study_dir')}]),
    ])
