"""The lockstep experiment graph of ``./bihap experiment policy-tracking`` (for full ROS installs).

    ros2 launch bihap_eval experiment.launch.py [waveform:=sine] [amplitude:=0.25] [omega:=0.1] \
        [checkpoint:=/path/policy.pt] [bag:=/path/new_bag] [max_steps:=250]

sim_node in lockstep (publishes /clock), policy_node waiting for the target of each step,
the reference generator on sim time (EF_t on /bihap/end_effect_target) and the recorder.
One test from the sim's start; ``./bihap experiment`` adds the per-test resets (conductor).
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description() -> LaunchDescription:
    amplitude = ParameterValue(LaunchConfiguration('amplitude'), value_type=float)
    omega = ParameterValue(LaunchConfiguration('omega'), value_type=float)
    max_steps = ParameterValue(LaunchConfiguration('max_steps'), value_type=int)
    return LaunchDescription([
        DeclareLaunchArgument('waveform', default_value='sine', description='sine | square'),
        DeclareLaunchArgument('amplitude', default_value='0.25', description='A (rad)'),
        DeclareLaunchArgument('omega', default_value='0.1', description='ω (rad per control step)'),
        DeclareLaunchArgument('checkpoint', default_value='', description="policy file; '' = shipped policy"),
        DeclareLaunchArgument('bag', default_value='', description="bag directory; '' = bihap_<date>-<time>"),
        DeclareLaunchArgument('max_steps', default_value='250', description='lockstep steps (0 = unlimited)'),
        Node(package='bihap_eval', executable='recorder', name='recorder', output='screen',
             parameters=[{'output': LaunchConfiguration('bag'), 'poll_period': 0.1}]),
        Node(package='bihap_sim', executable='sim_node', name='sim_node', output='screen',
             parameters=[{'mode': 'lockstep', 'initial_yaw': 0.0, 'max_steps': max_steps,
                          'lockstep_timeout': 30.0, 'wait_for_commander': True}]),
        Node(package='bihap_policy', executable='policy_node', name='policy_node', output='screen',
             parameters=[{'checkpoint': LaunchConfiguration('checkpoint'), 'wait_for_target': True,
                          # as the experiment's (TARGET_WAIT_S): at start-up a target can take
                          # longer than 1 s to reach a policy whose reader matched late (the
                          # generator re-sends it after 0.5 s of a stalled stream)
                          'target_wait': 10.0}]),
        Node(package='bihap_eval', executable='reference_generator', name='reference_generator',
             output='screen',
             parameters=[{'use_sim_time': True, 'waveform': LaunchConfiguration('waveform'),
                          'amplitude': amplitude, 'omega': omega, 'time_base': 'step', 'rate': 25.0,
                          'time_origin': 0.0}]),
    ])
