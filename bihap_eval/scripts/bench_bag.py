#!/usr/bin/env python3
"""Benchmark of bag recording and offline evaluation (prints numbers; not a test).

1. Recorder throughput: a publisher process sends pre-serialized messages
   (``publish(bytes)``) at a fixed rate for a few seconds to the ``recorder`` node
   (another process, SIGINT at the end); we count what the bag holds. Reported per
   rate and message size: offered msg/s and MB/s, recorded fraction. "Sustained
   without loss" = the highest offered rate with every message recorded.
2. Offline: write a large synthetic torque-test bag (500 Hz sensor + 100 Hz
   command + 25 Hz poses), then time signal extraction (decode) and all metrics
   (``bihap_eval.bags.metrics_cli.bag_metrics``): messages/s.

Run with the workspace environment, e.g.::

    ./bihap python bihap_eval/scripts/bench_bag.py                  # both parts
    ./bihap python bihap_eval/scripts/bench_bag.py --skip-recorder --messages 2000000

Keep it short on a shared machine: the defaults take about a minute.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

from bihap_eval.bags import metrics_cli
from bihap_eval.bags import storage as bagio
from bihap_eval.bags.message_types import MessageTypes
from bihap_eval.bags.signals import extract_signals
from bihap_eval.bags.storage import read_bag

_PUBLISHER = textwrap.dedent(
    """
    import sys, time
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from std_msgs.msg import ByteMultiArray
    rate, seconds, size, reliable = float(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3]), sys.argv[4] == 'reliable'
    rclpy.init()
    node = Node('bench_publisher')
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT)
    pub = node.create_publisher(ByteMultiArray, '/bihap/bench', qos)
    msg = ByteMultiArray(); msg.data = [b'x'] * size
    data = serialize_message(msg)
    deadline = time.monotonic() + 30
    while pub.get_subscription_count() < 1:
        if time.monotonic() > deadline:
            sys.exit('no subscriber')
        time.sleep(0.01)
    time.sleep(0.2)
    n = int(rate * seconds)
    t0 = time.monotonic()
    batch = max(1, int(rate / 1000))  # publish in small bursts to reach high rates with sleep pacing
    i = 0
    while i < n:
        for _ in range(min(batch, n - i)):
            pub.publish(data)
            i += 1
        due = t0 + i / rate
        dt = due - time.monotonic()
        if dt > 0:
            time.sleep(dt)
    elapsed = time.monotonic() - t0
    if reliable:
        pub.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
    print(n, elapsed, len(data), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    """
)


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(150 + os.getpid() % 50)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    here = Path(__file__).resolve().parents[1]
    env['PYTHONPATH'] = os.pathsep.join(p for p in (str(here), env.get('PYTHONPATH', '')) if p)
    return env


def bench_recorder(rate: float, seconds: float, size: int, executor: str, reliable: bool, tmp: Path) -> dict:
    """One recorder run: offered rate/size -> recorded fraction."""

    env = _env()
    bag = tmp / f'rec_{executor}_{int(rate)}_{size}_{int(reliable)}'
    rec = subprocess.Popen(
        [sys.executable, '-m', 'bihap_eval.bags.recorder', '--ros-args', '-p', f'output:={bag}',
         '-p', 'topics:=["/bihap/bench"]', '-p', 'poll_period:=0.1', '-p', f'executor:={executor}'],
        env=env, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        pub = subprocess.run(
            [sys.executable, '-c', _PUBLISHER, str(rate), str(seconds), str(size), 'reliable' if reliable else 'be'],
            env=env, capture_output=True, text=True, timeout=seconds + 90,
        )  # fmt: skip
        time.sleep(0.3)  # let the last messages drain into the recorder
        rec.send_signal(signal.SIGINT)
        rec.communicate(timeout=60)
    finally:
        if rec.poll() is None:
            rec.kill()
            rec.wait()
    if pub.returncode != 0:
        return {'error': pub.stderr[-500:]}
    n, elapsed, nbytes = pub.stdout.split()
    n, elapsed, nbytes = int(n), float(elapsed), int(nbytes)
    got = sum(s.count for s in bagio.BagReader(bag).topics().values())
    shutil.rmtree(bag, ignore_errors=True)
    return {
        'offered_msg_s': n / elapsed,
        'offered_MB_s': n * nbytes / elapsed / 1e6,
        'recorded': got,
        'published': n,
        'fraction': got / n if n else math.nan,
    }


def make_big_bag(path: Path, messages: int) -> float:
    """A torque test bag: sensor 500 Hz, command 100 Hz, object/goal poses 25 Hz. Returns write msg/s."""


    types = MessageTypes()
    ts = types.typestore
    types.info('bihap_msgs/msg/FeedbackCommand')
    T = ts.types
    v3 = T['geometry_msgs/msg/Vector3']

    def header(t: float, frame: str):  # noqa: ANN202
        sec = int(t)
        return T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec=sec, nanosec=int((t - sec) * 1e9)), frame_id=frame)

    def wrench(t: float, z: float) -> bytes:
        m = T['geometry_msgs/msg/WrenchStamped'](header=header(t, 'torque_sensor'),
                                                 wrench=T['geometry_msgs/msg/Wrench'](force=v3(x=0.0, y=0.0, z=0.0), torque=v3(x=0.0, y=0.0, z=z)))  # fmt: skip
        return bytes(ts.serialize_cdr(m, m.__msgtype__))

    def command(t: float, tau: float) -> bytes:
        m = T['bihap_msgs/msg/FeedbackCommand'](header=header(t, ''), torque=tau, vibration_amplitude=0.0,
                                                 vibration_frequency=0.0, task_state=T['bihap_msgs/msg/TaskState'](state=3))  # fmt: skip
        return bytes(ts.serialize_cdr(m, m.__msgtype__))

    def pose(t: float, yaw: float) -> bytes:
        m = T['geometry_msgs/msg/PoseStamped'](header=header(t, 'world'), pose=T['geometry_msgs/msg/Pose'](
            position=T['geometry_msgs/msg/Point'](x=0.0, y=0.0, z=0.0),
            orientation=T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))))  # fmt: skip
        return bytes(ts.serialize_cdr(m, m.__msgtype__))

    # per 0.04 s: 20 sensor + 4 command + 2 poses = 26 messages
    steps = max(1, messages // 26)
    t0 = time.perf_counter()
    n = 0
    with bagio.BagWriter(path, types=types) as w:
        w.add_topic('/bihap/device/torque_sensor', 'geometry_msgs/msg/WrenchStamped')
        w.add_topic('/bihap/feedback/command', 'bihap_msgs/msg/FeedbackCommand')
        w.add_topic('/bihap/object/pose', 'geometry_msgs/msg/PoseStamped')
        w.add_topic('/bihap/task/goal', 'geometry_msgs/msg/PoseStamped')
        # a few pre-serialized variants keep generation cheaper than the writer itself
        for k in range(steps):
            tb = 10.0 + k * 0.04
            for j in range(20):
                t = tb + j * 0.002
                w.write('/bihap/device/torque_sensor', int(t * 1e9), wrench(t, 0.015 * math.sin(8 * (t - 0.0126))))
            for j in range(4):
                t = tb + j * 0.01
                w.write('/bihap/feedback/command', int(t * 1e9) + 1, command(t, 0.015 * math.sin(8 * t)))
            yaw = 0.25 * np.sin(2.5 * tb)
            w.write('/bihap/task/goal', int(tb * 1e9) + 2, pose(tb, float(yaw)))
            w.write('/bihap/object/pose', int(tb * 1e9) + 3, pose(tb, float(0.25 * np.sin(2.5 * (tb - 0.06)))))
            n += 26
    return n / (time.perf_counter() - t0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--skip-recorder', action='store_true')
    ap.add_argument('--skip-offline', action='store_true')
    ap.add_argument('--seconds', type=float, default=3.0, help='publishing time per recorder run (s)')
    ap.add_argument('--rates', type=float, nargs='+', default=[1000, 3000, 10000], help='offered msg/s (small messages)')
    ap.add_argument('--bulk-rates', type=float, nargs='+', default=[200, 1000], help='offered msg/s of 64 KiB messages')
    ap.add_argument('--executors', nargs='+', default=['single', 'events'])
    ap.add_argument('--messages', type=int, default=600_000, help='size of the offline bag (messages)')
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix='bench_bag_'))
    try:
        if not args.skip_recorder:
            print('recorder throughput (reliable QoS, depth 1000; publisher and recorder are separate processes)')
            print(f"{'executor':>8} {'size B':>7} {'offered msg/s':>14} {'offered MB/s':>13} {'recorded':>10} {'fraction':>9}")
            for executor in args.executors:
                for size, rates in ((64, args.rates), (65536, args.bulk_rates)):
                    for rate in rates:
                        r = bench_recorder(rate, args.seconds, size, executor, True, tmp)
                        if 'error' in r:
                            print(f'{executor:>8} {size:>7} {rate:>14.0f}  error: {r["error"]}')
                            continue
                        print(f"{executor:>8} {size:>7} {r['offered_msg_s']:>14.0f} {r['offered_MB_s']:>13.2f} "
                              f"{r['recorded']:>10} {r['fraction']:>9.4f}")  # fmt: skip
        if not args.skip_offline:
            bag = tmp / 'big'
            wrate = make_big_bag(bag, args.messages)
            size = sum(f.stat().st_size for f in bag.iterdir())
            print(f'\noffline bag: {args.messages} messages, {size / 1e6:.1f} MB; written at {wrate:,.0f} msg/s')
            t0 = time.perf_counter()
            n_raw = sum(1 for _ in read_bag(bag))
            t_raw = time.perf_counter() - t0
            print(f'read raw (all topics): {n_raw:,} messages at {n_raw / t_raw:,.0f} msg/s')
            t0 = time.perf_counter()
            sig = extract_signals(bag)
            t_dec = time.perf_counter() - t0
            print(f'decode signals: {sig.messages_decoded:,} messages at {sig.messages_decoded / t_dec:,.0f} msg/s')
            t0 = time.perf_counter()
            res = metrics_cli.bag_metrics(bag)
            t_all = time.perf_counter() - t0
            print(f'decode + all metrics: {t_all:.2f} s = {res["decode"]["messages"] / t_all:,.0f} msg/s')
            for name, p in res['pairs'].items():
                keys = ('samples', 'rmse', 'latency_s', 'frequency_hz', 'fit_count')
                print(f'  {name}: ' + ', '.join(f'{k}={p[k]:.4g}' if isinstance(p.get(k), float) else f'{k}={p.get(k)}' for k in keys if k in p))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
