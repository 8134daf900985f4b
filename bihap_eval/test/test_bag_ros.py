"""rclpy-side helpers of the bag nodes: topic patterns, QoS conversion, message classes."""

from __future__ import annotations

import pytest

pytest.importorskip('rclpy')

from rclpy.qos import (  # noqa: E402
    DurabilityPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

from bihap_eval.bags import ros_io as bag_ros  # noqa: E402


def test_patterns() -> None:
    rx = bag_ros.compile_patterns(['/bihap/**', '/diagnostics', '/clock', '/a/*/c', '/x?'])
    for topic in ('/bihap/object/pose', '/bihap/a', '/diagnostics', '/clock', '/a/b/c', '/xy'):
        assert rx.match(topic), topic
    for topic in ('/rosout', '/clockwork', '/diagnostics_agg', '/a/b/b/c', '/xyz', '/bihap'):
        assert not rx.match(topic), topic
    assert bag_ros.compile_patterns(['**']).match('/anything/at/all')
    with pytest.raises(ValueError, match='no topic patterns'):
        bag_ros.compile_patterns(['', ' '])
    with pytest.raises(ValueError, match='absolute'):
        bag_ros.compile_patterns(['bihap/x'])


def test_qos_round_trip() -> None:
    from rclpy.duration import Duration

    q = bag_ros.qos_from_endpoint(qos_profile_sensor_data)
    assert q.reliability.name == 'BEST_EFFORT' and q.durability.name == 'VOLATILE'
    assert (q.deadline.sec, q.deadline.nsec) == (0, 0)  # a profile's "default" deadline
    endpoint = QoSProfile(depth=1, deadline=Duration(nanoseconds=2**63 - 1))  # as endpoint info reports it
    q_inf = bag_ros.qos_from_endpoint(endpoint)
    assert (q_inf.deadline.sec, q_inf.deadline.nsec) == (9223372036, 854775807)  # rmw infinite
    pub = bag_ros.publisher_qos([q], 50)
    assert pub.reliability == ReliabilityPolicy.BEST_EFFORT and pub.depth == 50
    assert bag_ros.publisher_qos([], 10).reliability == ReliabilityPolicy.RELIABLE


def test_subscription_matches_every_publisher() -> None:
    reliable_tl = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    sub = bag_ros.subscription_qos([reliable_tl], 100)
    assert sub.reliability == ReliabilityPolicy.RELIABLE and sub.durability == DurabilityPolicy.TRANSIENT_LOCAL
    mixed = bag_ros.subscription_qos([reliable_tl, qos_profile_sensor_data], 100)
    assert mixed.reliability == ReliabilityPolicy.BEST_EFFORT and mixed.durability == DurabilityPolicy.VOLATILE
    assert mixed.depth == 100


def test_get_message() -> None:
    from geometry_msgs.msg import PoseStamped

    assert bag_ros.get_message('geometry_msgs/msg/PoseStamped') is PoseStamped
    assert bag_ros.get_message('geometry_msgs/PoseStamped') is PoseStamped
    with pytest.raises(LookupError):
        bag_ros.get_message('no_such_pkg/msg/X')
    with pytest.raises(LookupError):
        bag_ros.get_message('geometry_msgs/msg/NoSuchType')
    with pytest.raises(LookupError):
        bag_ros.get_message('bad')


def test_split_ros_args_hands_the_tail_to_the_node() -> None:
    assert bag_ros.split_ros_args(["bag", "--rate", "2", "--ros-args", "-p", "x:=1"]) == (
        ["bag", "--rate", "2"], ["--ros-args", "-p", "x:=1"])
    assert bag_ros.split_ros_args(["bag"]) == (["bag"], [])
