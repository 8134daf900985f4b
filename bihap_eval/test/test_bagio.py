"""Bag writing/reading core: round trip, other readers, never overwrite, crash safety."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from bihap_eval.bags import storage as bagio
from bihap_eval.bags.message_types import MessageDefinitionError, MessageTypes

PKG_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope='module')
def types() -> MessageTypes:
    return MessageTypes()


_NUMPY = {'bool': np.bool_, 'byte': np.uint8, 'char': np.uint8, 'octet': np.uint8, 'float32': np.float32,
          'float64': np.float64, 'int8': np.int8, 'uint8': np.uint8, 'int16': np.int16, 'uint16': np.uint16,
          'int32': np.int32, 'uint32': np.uint32, 'int64': np.int64, 'uint64': np.uint64}  # fmt: skip


def _default(ts, desc):  # noqa: ANN001, ANN202
    kind, arg = desc
    if kind.name == 'BASE':
        name = arg[0]
        return '' if name in ('string', 'wstring') else (False if name == 'bool' else 0)
    if kind.name == 'NAME':
        return build(ts, arg)
    inner, n = arg
    if kind.name == 'ARRAY':
        if inner[0].name == 'BASE' and inner[1][0] in _NUMPY:
            return np.zeros(n, dtype=_NUMPY[inner[1][0]])
        return [_default(ts, inner) for _ in range(n)]
    if inner[0].name == 'BASE' and inner[1][0] in _NUMPY:
        return np.zeros(0, dtype=_NUMPY[inner[1][0]])
    return []


def build(ts, msgtype: str, **values):  # noqa: ANN001, ANN003, ANN201
    """A message of ``msgtype`` with default field values except ``values`` (robust to new fields)."""
    _, fields = ts.fielddefs[msgtype]
    kwargs = {name: values[name] if name in values else _default(ts, desc) for name, desc in fields}
    unknown = set(values) - set(kwargs)
    assert not unknown, f'{msgtype} has no fields {unknown}'
    return ts.types[msgtype](**kwargs)


def _messages(types: MessageTypes, n: int = 50) -> list[tuple[str, str, int, bytes]]:
    """A mixed set of serialized messages: (topic, msgtype, timestamp_ns, cdr)."""
    ts = types.typestore
    for t in ('bihap_msgs/msg/FeedbackCommand', 'bihap_msgs/msg/HandObservation'):
        types.info(t)  # registers the bihap types from the interface files
    T = ts.types['builtin_interfaces/msg/Time']
    H = ts.types['std_msgs/msg/Header']
    Pose = ts.types['geometry_msgs/msg/Pose']
    out = []
    t0 = 1_700_000_000_000_000_000
    for i in range(n):
        stamp = T(sec=i // 25, nanosec=(i % 25) * 40_000_000)
        yaw = 0.3 * np.sin(0.1 * i)
        pose = ts.types['geometry_msgs/msg/PoseStamped'](
            header=H(stamp=stamp, frame_id='world'),
            pose=Pose(
                position=ts.types['geometry_msgs/msg/Point'](x=0.0, y=0.0, z=0.1),
                orientation=ts.types['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=np.sin(yaw / 2), w=np.cos(yaw / 2)),
            ),
        )
        wrench = ts.types['geometry_msgs/msg/WrenchStamped'](
            header=H(stamp=stamp, frame_id='sensor'),
            wrench=ts.types['geometry_msgs/msg/Wrench'](
                force=ts.types['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0),
                torque=ts.types['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.01 * i),
            ),
        )
        fb = ts.types['bihap_msgs/msg/FeedbackCommand'](
            header=H(stamp=stamp, frame_id=''),
            torque=0.001 * i,
            vibration_amplitude=0.5,
            vibration_frequency=200.0,
            task_state=ts.types['bihap_msgs/msg/TaskState'](state=3),
        )
        obs = build(
            ts,
            'bihap_msgs/msg/HandObservation',
            header=H(stamp=stamp, frame_id='world'),
            step=i,
            joint_position=np.arange(24, dtype=np.float64) * 0.01 * i,
            object_orientation=np.array([0.0, 0.0, 0.0, 1.0]),
            object_yaw=float(yaw),
        )
        base = t0 + i * 40_000_000
        for k, (topic, msg) in enumerate(
            [
                ('/bihap/object/pose', pose),
                ('/bihap/device/torque_sensor', wrench),
                ('/bihap/feedback/command', fb),
                ('/bihap/hand/observation', obs),
            ]
        ):
            out.append((topic, msg.__msgtype__, base + k * 1000, bytes(ts.serialize_cdr(msg, msg.__msgtype__))))
    if n:
        diag_t = ts.types['diagnostic_msgs/msg/DiagnosticArray']
        st_t = ts.types['diagnostic_msgs/msg/DiagnosticStatus']
        kv = ts.types['diagnostic_msgs/msg/KeyValue']
        d = diag_t(
            header=H(stamp=T(sec=1, nanosec=0), frame_id=''),
            status=[st_t(level=1, name='rec', message='ok', hardware_id='', values=[kv(key='a', value='1')])],
        )
        out.append(('/diagnostics', d.__msgtype__, t0 + n * 40_000_000, bytes(ts.serialize_cdr(d, d.__msgtype__))))
    return out


QOS_RELIABLE = bagio.make_qos(reliability='reliable', durability='volatile')
QOS_SENSOR = bagio.make_qos(reliability='best_effort', durability='volatile')


def _write(path: Path, msgs: list[tuple[str, str, int, bytes]], types: MessageTypes) -> None:
    with bagio.BagWriter(path, types=types) as w:
        for topic, msgtype, _, _ in msgs:
            w.add_topic(topic, msgtype, [QOS_SENSOR if 'sensor' in topic else QOS_RELIABLE])
        for topic, _, t, data in msgs:
            w.write(topic, t, data)


def test_round_trip_and_metadata(tmp_path: Path, types: MessageTypes) -> None:
    msgs = _messages(types)
    bag = tmp_path / 'bag'
    _write(bag, msgs, types)
    got = list(bagio.read_bag(bag))
    assert [(m.topic, m.msgtype, m.timestamp, m.data) for m in got] == msgs
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9
    assert meta['storage_identifier'] == 'mcap'
    assert meta['message_count'] == len(msgs)
    counts = {t['topic_metadata']['name']: t['message_count'] for t in meta['topics_with_message_count']}
    assert counts == {'/bihap/object/pose': 50, '/bihap/device/torque_sensor': 50, '/bihap/feedback/command': 50,
                      '/bihap/hand/observation': 50, '/diagnostics': 1}  # fmt: skip
    by_topic = {t['topic_metadata']['name']: t['topic_metadata'] for t in meta['topics_with_message_count']}
    qos = by_topic['/bihap/device/torque_sensor']['offered_qos_profiles']
    assert isinstance(qos, list) and qos[0]['reliability'] == 'best_effort'
    assert qos[0]['deadline'] == {'sec': 9223372036, 'nsec': 854775807}
    assert by_topic['/bihap/object/pose']['type_description_hash'] == (
        'RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8'
    )
    assert by_topic['/bihap/feedback/command']['type_description_hash'].startswith('RIHS01_')
    # topic filter and time window
    only = list(bagio.read_bag(bag, topics=['/diagnostics']))
    assert len(only) == 1 and only[0].topic == '/diagnostics'
    window = list(bagio.read_bag(bag, topics=['/bihap/object/pose'], start=msgs[0][2], stop=msgs[0][2] + 10 * 40_000_000))
    assert len(window) == 10


def test_other_readers_decode_the_bag(tmp_path: Path, types: MessageTypes) -> None:
    """rosbags (types from the bag's own schemas) and mcap + mcap-ros2-support read it."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    msgs = _messages(types, 20)
    bag = tmp_path / 'bag'
    _write(bag, msgs, types)

    with AnyReader([bag]) as reader:
        assert reader.message_count == len(msgs)
        decoded = [(c.topic, reader.deserialize(d, c.msgtype)) for c, _, d in reader.messages()]
    fb = [m for t, m in decoded if t == '/bihap/feedback/command']
    assert [m.torque for m in fb] == pytest.approx([0.001 * i for i in range(20)])
    assert fb[0].task_state.state == 3

    with (bag / 'bag.mcap').open('rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        out = [(ch.topic, m) for _, ch, _, m in reader.iter_decoded_messages()]
        summary = reader.get_summary()
    assert len(out) == len(msgs)
    obs = [m for t, m in out if t == '/bihap/hand/observation']
    assert obs[5].step == 5
    assert list(obs[5].joint_position) == pytest.approx(list(np.arange(24) * 0.05))
    torque = [m.wrench.torque.z for t, m in out if t == '/bihap/device/torque_sensor']
    assert torque == pytest.approx([0.01 * i for i in range(20)])
    assert summary is not None and summary.statistics.message_count == len(msgs)
    schema_names = {s.name for s in summary.schemas.values()}
    assert 'bihap_msgs/msg/HandObservation' in schema_names


def test_decoded_reader(tmp_path: Path, types: MessageTypes) -> None:
    msgs = _messages(types, 5)
    bag = tmp_path / 'bag'
    _write(bag, msgs, types)
    dec = list(bagio.read_bag_decoded(bag, topics=['/bihap/hand/observation']))
    assert [m.msg.step for m in dec] == [0, 1, 2, 3, 4]
    assert dec[0].msgtype == 'bihap_msgs/msg/HandObservation'


def test_never_overwrites(tmp_path: Path, types: MessageTypes) -> None:
    bag = tmp_path / 'bag'
    _write(bag, _messages(types, 3), types)
    before = {p.name: p.read_bytes() for p in bag.iterdir()}
    with pytest.raises(bagio.BagExistsError, match='never overwritten'):
        bagio.BagWriter(bag, types=types)
    assert {p.name: p.read_bytes() for p in bag.iterdir()} == before
    empty = tmp_path / 'empty'
    empty.mkdir()
    with pytest.raises(bagio.BagExistsError):
        bagio.BagWriter(empty, types=types)
    (tmp_path / 'afile').write_text('x')
    with pytest.raises(bagio.BagExistsError):
        bagio.BagWriter(tmp_path / 'afile', types=types)


def test_topic_type_conflict_and_unknown_type(tmp_path: Path, types: MessageTypes) -> None:
    with bagio.BagWriter(tmp_path / 'bag', types=types) as w:
        w.add_topic('/a', 'geometry_msgs/msg/PoseStamped')
        w.add_topic('/a', 'geometry_msgs/msg/PoseStamped')  # idempotent
        with pytest.raises(bagio.BagError, match='recorded as'):
            w.add_topic('/a', 'std_msgs/msg/String')
        with pytest.raises(MessageDefinitionError):
            w.add_topic('/b', 'nopkg/msg/Nothing')
        with pytest.raises(bagio.BagError, match='not added'):
            w.write('/c', 1, b'\x00\x01\x00\x00')
        w.add_topic('/never', 'std_msgs/msg/String')  # a topic without messages
    summary = bagio.BagReader(tmp_path / 'bag').topics()
    assert summary['/never'].count == 0 and summary['/a'].msgtype == 'geometry_msgs/msg/PoseStamped'
    from mcap.reader import make_reader

    with (tmp_path / 'bag' / 'bag.mcap').open('rb') as f:
        assert list(make_reader(f).iter_messages()) == []


def test_flush_schedule(tmp_path: Path, types: MessageTypes) -> None:
    now = [0.0]
    msgs = _messages(types, 4)
    w = bagio.BagWriter(tmp_path / 'bag', types=types, flush_period=0.5, clock=lambda: now[0])
    w.add_topic(msgs[0][0], msgs[0][1])
    size0 = w.mcap_path.stat().st_size
    w.write(msgs[0][0], msgs[0][2], msgs[0][3])
    assert w.mcap_path.stat().st_size == size0  # still in the pending chunk
    assert not w.flush(force=False)
    now[0] = 0.6
    w.write(msgs[0][0], msgs[0][2] + 1, msgs[0][3])  # the due flush happens on this write
    assert w.flush_count == 1
    got = list(bagio.read_bag(tmp_path / 'bag'))  # readable while still open
    assert len(got) == 2
    w.close()
    assert len(list(bagio.read_bag(tmp_path / 'bag'))) == 2


_CHILD = textwrap.dedent(
    """
    import sys, time
    sys.path.insert(0, {pkg!r})
    from bihap_eval.bags import storage as bagio
    from bihap_eval.bags.message_types import MessageTypes
    types = MessageTypes()
    ts = types.typestore
    Clock = ts.types['rosgraph_msgs/msg/Clock']; T = ts.types['builtin_interfaces/msg/Time']
    w = bagio.BagWriter({bag!r}, types=types, flush_period=0.05)
    w.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
    i = 0
    flushes = 0
    while True:
        data = bytes(ts.serialize_cdr(Clock(clock=T(sec=i, nanosec=0)), 'rosgraph_msgs/msg/Clock'))
        w.write('/clock', 1_000_000_000 + i, data)  # flushes itself when the period is due
        i += 1
        if w.flush_count != flushes:  # everything written so far is in the file now
            flushes = w.flush_count
            print(i, flush=True)
        time.sleep(0.0002)
    """
)


def test_sigkill_leaves_a_readable_bag_and_reindex_completes_it(tmp_path: Path) -> None:
    bag = tmp_path / 'crash'
    proc = subprocess.Popen(
        [sys.executable, '-c', _CHILD.format(pkg=str(PKG_ROOT), bag=str(bag))],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        flushed = 0
        assert proc.stdout is not None
        for line in proc.stdout:  # each line: the count flushed to the file
            flushed = int(line)
            if flushed >= 300:
                break
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert flushed >= 300
    assert not (bag / 'metadata.yaml').exists()
    reader = bagio.BagReader(bag)
    assert not reader.indexed
    got = list(reader.messages())
    assert len(got) >= flushed
    assert [m.timestamp for m in got] == [1_000_000_000 + i for i in range(len(got))]
    # the mcap package's stream reader reads the same messages up to the torn tail
    from mcap.exceptions import EndOfFile
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    n_mcap = 0
    with reader.mcap.open('rb') as f:
        try:
            for rec in StreamReader(f).records:
                n_mcap += isinstance(rec, Message)
        except EndOfFile:
            pass
    assert n_mcap == len(got)

    new = bagio.reindex(bag)
    assert new == bag / 'crash.mcap'
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == len(got)
    from rosbags.rosbag2 import Reader

    with Reader(bag) as r:
        assert r.message_count == len(got)
        assert [c.msgtype for c in r.connections] == ['rosgraph_msgs/msg/Clock']
    assert [m.data for m in bagio.read_bag(bag)] == [m.data for m in got]
    with pytest.raises(bagio.BagError, match='complete already'):
        bagio.reindex(bag)


@settings(max_examples=25, deadline=None)
@given(cut=st.integers(min_value=0, max_value=10**9))
def test_any_truncation_reads_a_prefix(tmp_path_factory: pytest.TempPathFactory, cut: int) -> None:
    """A file cut at any byte (a crash mid-write) reads without error, as a prefix."""
    types = _types_cache()
    src = _complete_bag(tmp_path_factory, types)
    data = (src / 'src.mcap').read_bytes()
    n = cut % (len(data) + 1)
    d = tmp_path_factory.mktemp('cut')
    (d / 'cut.mcap').write_bytes(data[:n])
    full = [m.data for m in bagio.read_bag(src)]
    try:
        got = [m.data for m in bagio.read_bag(d)]
    except Exception as err:  # only a file too short to be an MCAP at all may fail
        assert n < 20, f'cut at {n} of {len(data)}: {err!r}'
        return
    assert got == full[: len(got)]


_TYPES: list[MessageTypes] = []
_SRC: list[Path] = []


def _types_cache() -> MessageTypes:
    if not _TYPES:
        _TYPES.append(MessageTypes())
    return _TYPES[0]


def _complete_bag(factory: pytest.TempPathFactory, types: MessageTypes) -> Path:
    if not _SRC:
        root = factory.mktemp('src')
        bag = root / 'src'
        with bagio.BagWriter(bag, types=types, flush_period=0.0) as w:  # one chunk per message
            for topic, msgtype, t, data in _messages(types, 6):
                w.add_topic(topic, msgtype)
                w.write(topic, t, data)
        _SRC.append(bag)
    return _SRC[0]


def test_installed_hash_matches_typestore(types: MessageTypes) -> None:
    """Where the ROS wheels installed a type description, rosbags' RIHS01 agrees with it."""
    for msgtype in ('sensor_msgs/msg/Imu', 'geometry_msgs/msg/WrenchStamped', 'diagnostic_msgs/msg/DiagnosticArray'):
        info = types.info(msgtype)
        assert info.rihs01 == types.typestore.hash_rihs01(msgtype)
        assert info.source.endswith('.msg')
    installed = [r for r in types._roots if (r / 'bihap_msgs' / 'msg' / 'FeedbackCommand.json').is_file()]  # noqa: SLF001
    if installed:  # a built workspace: rosidl's hash must equal rosbags' (else bags carry a wrong hash)
        data = json.loads((installed[0] / 'bihap_msgs' / 'msg' / 'FeedbackCommand.json').read_text())
        assert data['type_hashes'][0]['hash_string'] == types.typestore.hash_rihs01('bihap_msgs/msg/FeedbackCommand')


def test_make_qos() -> None:
    q = bagio.make_qos(reliability='best_effort', durability='transient_local', deadline_ns=1_500_000_000)
    assert q.deadline.sec == 1 and q.deadline.nsec == 500_000_000
    assert q.lifespan.sec == 9223372036
    with pytest.raises(ValueError, match='unknown QoS'):
        bagio.make_qos(reliability='sometimes')


def test_reader_errors(tmp_path: Path) -> None:
    with pytest.raises(bagio.BagError, match='no bag'):
        bagio.BagReader(tmp_path / 'missing')
    (tmp_path / 'd').mkdir()
    with pytest.raises(bagio.BagError, match='no .mcap'):
        bagio.BagReader(tmp_path / 'd')
