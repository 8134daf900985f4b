"""Signals + metrics from a synthetic bag with known answers (``./bihap metrics BAG --json``)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from bihap_eval.bags import metrics_cli as metrics_cli
from bihap_eval.bags import signals as signals
from bihap_eval.bags import storage as bagio
from bihap_eval.bags.message_types import MessageTypes

DELAY = 0.12  # s, object yaw behind the goal
YAW0 = 3.0  # rad, initial yaw: the goal wraps past pi, the unwrapping must cope


@pytest.fixture(scope='module')
def types() -> MessageTypes:
    t = MessageTypes()
    t.info('bihap_msgs/msg/FeedbackCommand')
    return t


def _stamp(ts, t: float):
    return ts.types['builtin_interfaces/msg/Time'](sec=int(t), nanosec=int(round((t - int(t)) * 1e9)) % 1_000_000_000)


def _pose(ts, t: float, yaw: float, frame: str = 'world') -> bytes:
    T = ts.types
    msg = T['geometry_msgs/msg/PoseStamped'](
        header=T['std_msgs/msg/Header'](stamp=_stamp(ts, t), frame_id=frame),
        pose=T['geometry_msgs/msg/Pose'](
            position=T['geometry_msgs/msg/Point'](x=0.0, y=0.0, z=0.0),
            orientation=T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)),
        ),
    )
    return bytes(ts.serialize_cdr(msg, msg.__msgtype__))


def _wrench(ts, t: float, tz: float) -> bytes:
    T = ts.types
    v3 = T['geometry_msgs/msg/Vector3']
    msg = T['geometry_msgs/msg/WrenchStamped'](
        header=T['std_msgs/msg/Header'](stamp=_stamp(ts, t), frame_id='torque_sensor'),
        wrench=T['geometry_msgs/msg/Wrench'](force=v3(x=0.0, y=0.0, z=0.0), torque=v3(x=0.1, y=0.2, z=tz)),
    )
    return bytes(ts.serialize_cdr(msg, msg.__msgtype__))


def _feedback(ts, t: float, torque: float) -> bytes:
    T = ts.types
    msg = T['bihap_msgs/msg/FeedbackCommand'](
        header=T['std_msgs/msg/Header'](stamp=_stamp(ts, t), frame_id='abc'),
        torque=torque,
        vibration_amplitude=0.0,
        vibration_frequency=0.0,
        task_state=T['bihap_msgs/msg/TaskState'](state=3),
    )
    return bytes(ts.serialize_cdr(msg, msg.__msgtype__))


def _sine_bag(path: Path, types: MessageTypes) -> None:
    """Goal yaw sine at 25 Hz (policy test, 0.1 rad/step), object yaw delayed by DELAY."""
    ts = types.typestore
    amp, omega = 0.25, 2.5
    with bagio.BagWriter(path, types=types) as w:
        w.add_topic('/bihap/end_effect_target', 'geometry_msgs/msg/PoseStamped')
        w.add_topic('/bihap/object/pose', 'geometry_msgs/msg/PoseStamped')
        for k in range(int(47.3 * 25)):  # a non-integer number of periods
            t = 100.0 + k * 0.04
            goal = YAW0 + amp * math.sin(omega * (t - 100.0))
            obj = YAW0 + amp * math.sin(omega * (t - 100.0 - DELAY))
            w.write('/bihap/end_effect_target', int(t * 1e9) + 5, _pose(ts, t, goal))
            w.write('/bihap/object/pose', int(t * 1e9) + 900_000, _pose(ts, t, obj, frame='cube_frame'))


def test_sine_bag_yaw_metrics(tmp_path: Path, types: MessageTypes) -> None:
    bag = tmp_path / 'sine'
    _sine_bag(bag, types)
    res = metrics_cli.bag_metrics(bag)
    yaw = res['pairs']['yaw']
    assert yaw['kind'] == 'continuous' and yaw['time_base'] == 'header'
    assert yaw['latency_s'] == pytest.approx(DELAY, abs=2e-3)
    assert yaw['frequency_hz'] == pytest.approx(2.5 / (2 * math.pi), rel=1e-3)
    # RMSE of a sine minus its delayed copy: A * sqrt(2) * |sin(omega D / 2)|
    expected = 0.25 * math.sqrt(2) * abs(math.sin(2.5 * DELAY / 2))
    assert yaw['rmse'] == pytest.approx(expected, rel=0.02)
    err = 0.25 * 2 * np.abs(np.sin(2.5 * DELAY / 2) * np.cos(2.5 * (np.arange(yaw['samples']) * 0.04 - DELAY / 2)))
    assert yaw['fit_count'] == pytest.approx(int(np.count_nonzero(err <= math.radians(1.6))), abs=3)
    assert 'torque' not in res['pairs']
    assert res['decode']['messages'] == 2 * yaw['samples']


def _square_torque_bag(path: Path, types: MessageTypes, zeta: float, wn: float) -> None:
    """Commanded square torque at 100 Hz (and at its edges), sensor (second-order response) at 500 Hz."""
    ts = types.typestore
    amp, omega = 0.02, 5.0
    t = np.arange(0.0, 6.0, 0.002)
    cmd = amp * np.sign(np.sin(omega * t))
    cmd[0] = amp
    sys2 = signal.StateSpace([[0.0, 1.0], [-(wn**2), -2 * zeta * wn]], [[0.0], [wn**2]], [[1.0, 0.0]], [[0.0]])
    _, meas, _ = signal.lsim(sys2, cmd, t, X0=[amp, 0.0])
    with bagio.BagWriter(path, types=types) as w:
        w.add_topic('/bihap/feedback/command', 'bihap_msgs/msg/FeedbackCommand')
        w.add_topic('/bihap/device/torque_sensor', 'geometry_msgs/msg/WrenchStamped')
        for k, tk in enumerate(t):
            if k % 5 == 0 or cmd[k] != cmd[k - 1]:  # 100 Hz, plus each edge of the square
                w.write('/bihap/feedback/command', int((50 + tk) * 1e9), _feedback(ts, 50 + tk, float(cmd[k])))
            w.write('/bihap/device/torque_sensor', int((50 + tk) * 1e9) + 1000, _wrench(ts, 50 + tk, float(meas[k])))


def test_square_bag_torque_metrics_via_cli(tmp_path: Path, types: MessageTypes, capsys: pytest.CaptureFixture[str]) -> None:
    zeta, wn = 0.4, 60.0
    bag = tmp_path / 'square'
    _square_torque_bag(bag, types, zeta, wn)
    assert metrics_cli.main([str(bag), '--json']) == 0
    res = json.loads(capsys.readouterr().out)
    tq = res['pairs']['torque']
    assert tq['kind'] == 'step'
    assert tq['unit'] == 'N·m'
    mp = math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2))
    wd = wn * math.sqrt(1 - zeta**2)
    from scipy.optimize import brentq

    def y(x: float) -> float:
        return 1 - math.exp(-zeta * wn * x) / math.sqrt(1 - zeta**2) * math.sin(wd * x + math.acos(zeta))

    rise = brentq(lambda x: y(x) - 0.9, 1e-9, math.pi / wd)
    assert tq['steps'] == 9
    assert tq['steps_reached'] == 9
    assert tq['rise_time_s'] == pytest.approx(rise, abs=0.003)
    assert tq['step_overshoot_pct'] == pytest.approx(100 * mp, abs=0.5)
    assert tq['overshoot_pct'] == pytest.approx(200 * mp, abs=1.0)  # Eq. 9: peak against A of a +-A swing
    assert tq['amplitude'] == pytest.approx(0.02)
    assert tq['latency_s'] > 0
    assert 'fit_count' not in tq


def test_signals_fallbacks_and_drops(tmp_path: Path, types: MessageTypes) -> None:
    ts = types.typestore
    bag = tmp_path / 'mixed'
    with bagio.BagWriter(bag, types=types) as w:
        w.add_topic('/bihap/task/goal', 'geometry_msgs/msg/PoseStamped')
        w.add_topic('/bihap/object/pose', 'geometry_msgs/msg/PoseStamped')
        w.add_topic('/bihap/device/torque_sensor', 'std_msgs/msg/String')  # wrong type: dropped, counted
        w.write('/bihap/task/goal', 1_000, _pose(ts, 0.0, 0.5))  # zero stamp: header unusable
        for k in range(50):
            w.write('/bihap/object/pose', 2_000 + k * 40_000_000, _pose(ts, 1.0 + k * 0.04, 0.5 - 0.5 * 0.9**k))
        s = ts.types['std_msgs/msg/String'](data='x')
        w.write('/bihap/device/torque_sensor', 5_000, bytes(ts.serialize_cdr(s, s.__msgtype__)))
    sig = signals.extract_signals(bag)
    assert sorted(sig.series) == ['goal_yaw', 'object_yaw']
    assert sum(sig.dropped.values()) == 1
    pairs = signals.tracking_pairs(sig)
    assert pairs['yaw'].time_base == 'receive'
    assert pairs['yaw'].t.size == 50
    res = metrics_cli.bag_metrics(bag)
    assert res['pairs']['yaw']['kind'] == 'constant'
    assert res['pairs']['yaw']['fit_count'] > 0


def test_cli_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert metrics_cli.main([str(tmp_path / 'nope')]) == 2
    assert 'no bag' in capsys.readouterr().err


def test_yaw_helpers() -> None:
    assert signals.wrap_angle(math.pi) == pytest.approx(-math.pi)
    np.testing.assert_array_equal(
        signals.zoh_resample(np.array([1.0, 2.0]), np.array([10.0, 20.0]), np.array([0.5, 1.0, 1.5, 2.5])),
        [np.nan, 10.0, 10.0, 20.0],
    )


def test_torque_sine_latency_uses_own_sample_times(tmp_path: Path, types: MessageTypes) -> None:
    """100 Hz command, 500 Hz sensor delayed by 12.6 ms: the latency comes out as 12.6 ms,
    not 12.6 ms minus the ~5 ms a zero-order hold of the command would hide."""
    ts = types.typestore
    bag = tmp_path / 'torque_sine'
    delay, omega, amp = 0.0126, 8.0, 0.015
    with bagio.BagWriter(bag, types=types) as w:
        w.add_topic('/bihap/feedback/command', 'bihap_msgs/msg/FeedbackCommand')
        w.add_topic('/bihap/device/torque_sensor', 'geometry_msgs/msg/WrenchStamped')
        for k in range(3000):
            t = 20.0 + k * 0.002
            if k % 5 == 0:
                w.write('/bihap/feedback/command', int(t * 1e9), _feedback(ts, t, amp * math.sin(omega * t)))
            w.write('/bihap/device/torque_sensor', int(t * 1e9) + 10, _wrench(ts, t, amp * math.sin(omega * (t - delay))))
    tq = metrics_cli.bag_metrics(bag)['pairs']['torque']
    assert tq['kind'] == 'continuous'
    assert tq['latency_s'] == pytest.approx(delay, abs=2e-4)
    assert tq['gain'] == pytest.approx(1.0, abs=0.01)
