"""Recorder and player over real topics (installed executables, private ROS domain).

- record -> replay -> record gives identical payloads and counts on every topic;
- SIGINT (and SIGTERM) finalise the bag: mcap + mcap-ros2-support (not rosbags)
  decode it and its counts match metadata.yaml;
- SIGKILL leaves everything older than ~1 s readable; reindex completes the bag;
- a second recorder on an existing path refuses with a clear error;
- the player loops and publishes /clock in bag time; SIGINT stops it cleanly.

Uses the harness fixtures of tests/conftest.py (``launch_node``, ``probe``).
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from bihap_eval.bags import storage as bagio

N_MSGS = 120
RECORD_TOPICS = ['/bihap/**', '/clock']

try:
    from bihap_msgs.msg import FeedbackCommand
except ImportError:  # the workspace is not built: record the standard types only
    FeedbackCommand = None


def _publishers(probe: Any) -> dict[str, Any]:
    """Publishers on the test probe, each waiting for the recorder to subscribe."""
    best_effort = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
    pubs = {
        '/bihap/object/pose': probe.publisher('/bihap/object/pose', PoseStamped, 100, wait_for_subscribers=1, timeout=30),
        '/bihap/device/torque_sensor': probe.publisher(
            '/bihap/device/torque_sensor', WrenchStamped, best_effort, wait_for_subscribers=1, timeout=30
        ),
        '/clock': probe.publisher('/clock', Clock, 100, wait_for_subscribers=1, timeout=30),
    }
    if FeedbackCommand is not None:
        pubs['/bihap/feedback/command'] = probe.publisher(
            '/bihap/feedback/command', FeedbackCommand, 100, wait_for_subscribers=1, timeout=30
        )
    return pubs


def _publish_one(pubs: dict[str, Any], i: int) -> None:
    sec, nsec = divmod(time.time_ns(), 1_000_000_000)
    p = PoseStamped()
    p.header.stamp.sec, p.header.stamp.nanosec = sec, nsec
    p.header.frame_id = 'world'
    p.pose.position.x = float(i)
    p.pose.orientation.w = 1.0
    pubs['/bihap/object/pose'].publish(p)
    w = WrenchStamped()
    w.header.stamp = p.header.stamp
    w.wrench.torque.z = 0.001 * i
    pubs['/bihap/device/torque_sensor'].publish(w)
    c = Clock()
    c.clock.sec = i
    pubs['/clock'].publish(c)
    if FeedbackCommand is not None:
        f = FeedbackCommand()
        f.header.stamp = p.header.stamp
        f.torque = 0.0001 * i
        pubs['/bihap/feedback/command'].publish(f)


def _publish(pubs: dict[str, Any], n: int, hz: float) -> None:
    period = 1.0 / hz
    t0 = time.monotonic()
    for i in range(n):
        _publish_one(pubs, i)
        delay = t0 + (i + 1) * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)  # pacing the publication rate, not synchronisation
    from rclpy.duration import Duration

    for pub in pubs.values():
        pub.wait_for_all_acked(Duration(seconds=10))


def _recorder(launch_node: Any, out: str, **params: Any) -> Any:
    return launch_node('bihap_eval', 'recorder', params={
        'output': out, 'topics': RECORD_TOPICS, 'poll_period': 0.1, **params})  # fmt: skip


def _by_topic(bag: Path) -> dict[str, list[bytes]]:
    out: dict[str, list[bytes]] = {}
    for m in bagio.read_bag(bag):
        out.setdefault(m.topic, []).append(m.data)
    return out


def test_record_replay_record_identical(tmp_path: Path, launch_node: Any, probe: Any) -> None:
    rec_a = _recorder(launch_node, 'bag_a')
    pubs = _publishers(probe)
    _publish(pubs, N_MSGS, 200.0)
    rec_a.assert_clean_exit(rec_a.stop())
    for pub in pubs.values():  # only the player publishes during the replay
        probe.node.destroy_publisher(pub)
    bag_a = tmp_path / 'bag_a'
    assert (bag_a / 'metadata.yaml').is_file()
    a = _by_topic(bag_a)
    expected_topics = {'/bihap/object/pose', '/bihap/device/torque_sensor', '/clock'}
    if FeedbackCommand is not None:
        expected_topics.add('/bihap/feedback/command')
    assert expected_topics <= set(a)
    assert len(a['/bihap/object/pose']) == N_MSGS  # reliable: nothing lost
    assert len(a['/clock']) == N_MSGS

    # replay A (with its /clock) while recorder B records
    rec_b = _recorder(launch_node, 'bag_b')
    player = launch_node('bihap_eval', 'player', params={
        'bag': str(bag_a), 'clock': 'bag', 'topics': RECORD_TOPICS,
        'wait_for_subscribers': 1, 'wait_timeout': 60.0})  # fmt: skip
    player.assert_clean_exit(player.wait(timeout=120))
    rec_b.assert_clean_exit(rec_b.stop())
    b = _by_topic(tmp_path / 'bag_b')
    assert set(b) == set(a)
    for topic in a:
        if topic == '/bihap/device/torque_sensor':
            # best effort on both hops (player -> recorder B): what arrives is A's messages in A's
            # order, byte for byte, but a loaded machine may drop some; a broken replay gives none
            it = iter(a[topic])
            assert all(any(x == y for y in it) for x in b[topic]), f'{topic}: not a subsequence of bag A'
            assert len(b[topic]) >= 0.5 * len(a[topic]), (len(b[topic]), len(a[topic]))
        else:
            assert b[topic] == a[topic], f'payloads differ on {topic}'
    # QoS travelled too: the sensor topic was offered best effort in both bags
    for bag in (bag_a, tmp_path / 'bag_b'):
        topics = bagio.BagReader(bag).topics()
        assert topics['/bihap/device/torque_sensor'].qos[0].reliability.name == 'BEST_EFFORT'
        assert topics['/bihap/object/pose'].qos[0].reliability.name == 'RELIABLE'


def test_sigint_bag_decodes_with_mcap_ros2_support(tmp_path: Path, launch_node: Any, probe: Any) -> None:
    """SIGINT via the CLI; mcap + mcap-ros2-support (not rosbags) decode it; counts match metadata.yaml."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    rec = launch_node.command(
        [sys.executable, '-m', 'bihap_eval.bags.record_cli', '-o', 'bag', *RECORD_TOPICS, '--poll-period', '0.1'],
        label=('bihap', 'record'),
    )
    _publish(_publishers(probe), 50, 100.0)
    rec.assert_clean_exit(rec.stop())
    bag = tmp_path / 'bag'
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    expected = {t['topic_metadata']['name']: t['message_count'] for t in meta['topics_with_message_count']}
    counts: dict[str, int] = {}
    with (bag / meta['relative_file_paths'][0]).open('rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, msg in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == '/bihap/object/pose':
                assert msg.header.frame_id == 'world'
            if channel.topic == '/bihap/feedback/command':
                assert msg.torque == pytest.approx(0.0001 * (counts[channel.topic] - 1))
    assert counts == {t: n for t, n in expected.items() if n}
    assert expected['/bihap/object/pose'] == 50
    assert meta['message_count'] == sum(counts.values())


def test_sigterm_finalises_too(tmp_path: Path, launch_node: Any, probe: Any) -> None:
    rec = _recorder(launch_node, 'bag')
    _publish(_publishers(probe), 20, 100.0)
    rec.stopped = True
    rec.process.send_signal(signal.SIGTERM)
    assert rec.wait(timeout=30) == 0
    assert bagio.BagReader(tmp_path / 'bag').indexed


def test_sigkill_keeps_data_older_than_a_few_flush_periods(tmp_path: Path, launch_node: Any, probe: Any) -> None:
    rec = _recorder(launch_node, 'bag', flush_period=0.5)
    pubs = _publishers(probe)
    stop = threading.Event()

    def run() -> None:
        i = 0
        while not stop.is_set():
            _publish_one(pubs, i)
            i += 1
            stop.wait(0.005)  # 200 Hz pacing

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    bag = tmp_path / 'bag'
    try:
        deadline = time.monotonic() + 30
        while not any(True for _ in bagio.read_bag(bag, ['/bihap/object/pose'])):  # first chunk on disk
            assert time.monotonic() < deadline, 'nothing reached the file'
            stop.wait(0.05)
        time.sleep(1.5)  # the scenario: record a while, then crash
        killed_at = time.time_ns()
        rec.stopped = True
        rec.process.send_signal(signal.SIGKILL)
        rec.wait(timeout=10)
    finally:
        stop.set()
        thread.join(timeout=10)

    assert not (bag / 'metadata.yaml').exists()
    poses = list(bagio.read_bag_decoded(bag, ['/bihap/object/pose']))
    seq = [int(m.msg.pose.position.x) for m in poses]
    stamps = [m.msg.header.stamp.sec * 1_000_000_000 + m.msg.header.stamp.nanosec for m in poses]
    assert seq == list(range(seq[0], seq[0] + len(seq))), 'a gap in the recorded sequence'
    # flush_period 0.5 s: what is older than that is on disk; 2 s leaves a loaded machine room to
    # schedule the recorder's flush (a recorder that only writes at a clean stop leaves nothing)
    assert stamps[-1] >= killed_at - 2_000_000_000, 'data older than 2 s missing after SIGKILL'

    bagio.reindex(bag)
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count'] for t in meta['topics_with_message_count']}
    assert counts['/bihap/object/pose'] == len(seq)


def test_second_recorder_on_existing_path_refuses(tmp_path: Path, launch_node: Any) -> None:
    first = _recorder(launch_node, 'bag')
    first.wait_for_output(r'recording \[', timeout=30)
    assert (tmp_path / 'bag' / 'bag.mcap').exists()
    second = launch_node('bihap_eval', 'recorder', params={'output': 'bag'}, expected_exit={1})
    assert second.wait(timeout=60) == 1
    out = second.output()
    assert 'exists already' in out and 'never overwritten' in out
    first.assert_clean_exit(first.stop())
    assert bagio.BagReader(tmp_path / 'bag').indexed  # the first recorder's bag is intact and complete


def test_player_loop_playback_clock_and_sigint(tmp_path: Path, launch_node: Any, probe: Any) -> None:
    """--loop --clock playback: /clock runs in bag time, SIGINT stops cleanly."""
    from bihap_eval.bags.message_types import MessageTypes

    types = MessageTypes()
    ts = types.typestore
    T = ts.types
    msg = T['geometry_msgs/msg/PoseStamped'](
        header=T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec=1, nanosec=0), frame_id='w'),
        pose=T['geometry_msgs/msg/Pose'](
            position=T['geometry_msgs/msg/Point'](x=0.0, y=0.0, z=0.0),
            orientation=T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
    )
    data = bytes(ts.serialize_cdr(msg, msg.__msgtype__))
    bag = tmp_path / 'src'
    t0 = 7_000_000_000
    with bagio.BagWriter(bag, types=types) as w:
        w.add_topic('/bihap/object/pose', 'geometry_msgs/msg/PoseStamped', [bagio.make_qos()])
        for i in range(20):
            w.write('/bihap/object/pose', t0 + i * 25_000_000, data)
    player = launch_node.command(
        [sys.executable, '-m', 'bihap_eval.bags.play_cli', str(bag), '--loop', '--clock', 'playback', '--clock-rate', '50'],
        label=('bihap', 'play'),
    )
    clocks = probe.wait_for_messages('/clock', Clock, n=40, timeout=60)  # 0.8 s: the 0.5 s bag loops
    stamps = [c.clock.sec * 1_000_000_000 + c.clock.nanosec for c in clocks]
    assert all(t0 <= s <= t0 + 500_000_000 for s in stamps), stamps
    assert any(b < a for a, b in zip(stamps, stamps[1:])), 'no loop back to the start seen'
    poses = probe.wait_for_messages('/bihap/object/pose', PoseStamped, n=25, timeout=60)
    assert all(p.header.frame_id == 'w' for p in poses)
    player.assert_clean_exit(player.stop())
    assert 'published' in player.output()


def test_recorder_parameters_are_validated(tmp_path: Path, launch_node: Any, probe: Any) -> None:
    rec = _recorder(launch_node, 'bag')
    probe.wait_for_node('recorder', timeout=30)
    ok, bad = probe.set_parameters('recorder', {'flush_period': 0.2}), probe.set_parameters('recorder', {'flush_period': 9.0})
    assert ok[0].successful and not bad[0].successful
    assert 'flush_period' in bad[0].reason
    assert not probe.set_parameters('recorder', {'output': 'elsewhere'})[0].successful  # read-only
    assert probe.get_parameters('recorder', ['flush_period'])['flush_period'] == 0.2
    rec.assert_clean_exit(rec.stop())
