#!/usr/bin/env python3
"""Haptic-loop latency benchmark: every path of the loop in one run, as ratios to a bare hop.

    ./bihap python bihap_eval/scripts/bench_loop.py [--reversals 300] [--event-driven true|false]
        [--rate-hz 25] [--json out/bench_loop.json]

Real node processes (``feedback_node``, ``device_bridge``) on their own ROS domain; this
process is the test side (an rclpy node) *and* the device: a pty speaking the wire protocol
(:class:`bihap_device.emulator_server.PtyTransport` + the device's handshake,
:class:`bihap_device.session.DeviceSessions`) that streams IMU 200 Hz, motor state 100 Hz and
torque-sensor 500 Hz frames like the device, and time-stamps every torque frame the bridge
writes when it arrives (between its stream's 0.5 ms ticks it blocks on the pty; until session 16
it slept 0.5 ms between polls, which added 0-0.5 ms to every command path's numbers). All times are ``time.monotonic()`` of this machine (one clock for every process).

Paths (p50 / p99 over the samples, ms, and as a ratio to the bare hop's p50 / p99):

1. ``bare hop``: one rclpy publish -> receive between two processes (an echo process spinning
   ``rclpy.spin``'s ``SingleThreadedExecutor``; round trip / 2), same QoS as the loop's streams:
   the reference of every ratio. ``bare hop (events executor)``: the same through an echo on
   rclpy's ``EventsExecutor``, which the nodes spin by default (``BIHAP_EXECUTOR``), so a reader
   can tell what the executor gives from what the nodes' own code does.
2. ``command -> frame``: a FeedbackCommand published -> the TorqueCommand frame on the link
   (the bridge alone; torque reversals +-0.02 N*m at 50 Hz).
3. ``pose -> torque frame``: an object pose published -> the first torque frame on the link
   that changed (feedback node + bridge). The goal is fixed at yaw 0 and the cube pose jumps
   between +-0.3 rad every 4 poses at 25 Hz, so each jump reverses the torque; also reported:
   ``reversal sign``, from that first changed frame to the first frame of the new sign (the
   bridge's slew limit).
   ``pose -> torque frame floor``: the same topology with no work in it - a pose published ->
   a relay process (events executor, raw messages) publishes a ready FeedbackCommand -> a second
   relay writes a ready frame on a pty of this process's -> read here: what two rclpy hops and a
   pty write cost on this machine at this minute; the path's ``p50_ratio_to_floor`` says what the
   feedback node's and the bridge's own work adds.
4. ``IMU frame -> EF_t``: an IMU frame written on the link -> the ``/bihap/end_effect_target``
   carrying it received (the device's yaw steps by 0.2 rad every 8 samples, 40 ms).

CPU: each node process's CPU over the run (% of one core, from /proc), and the bridge's
per-thread CPU. This is a benchmark, not a test: numbers depend on the machine and its load.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import random
import select
import signal
import subprocess
import sys
import tempfile
import threading
import time
import tty
from pathlib import Path

import numpy as np
import rclpy
from ament_index_python.packages import get_package_prefix
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from bihap_common.node_main import executor_kind
from bihap_device import protocol as p
from bihap_device.emulator_server import PtyTransport
from bihap_device.session import DeviceSessions
from bihap_eval.workspace import git_revision
from bihap_msgs.msg import FeedbackCommand

STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)
GOAL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
DEVICE_ID = "bench-device"
CLK_TCK = os.sysconf("SC_CLK_TCK")

ECHO = r'''
import sys, rclpy
from rclpy.qos import QoSProfile, HistoryPolicy, ReliabilityPolicy, DurabilityPolicy
from geometry_msgs.msg import PoseStamped
from bihap_common.node_main import make_executor
qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                 durability=DurabilityPolicy.VOLATILE)
kind = sys.argv[1]
rclpy.init()
n = rclpy.create_node("bench_echo_" + kind)
pub = n.create_publisher(PoseStamped, "/bench/pong_" + kind, qos)
n.create_subscription(PoseStamped, "/bench/ping_" + kind, pub.publish, qos)
ex = make_executor(kind)
ex.add_node(n)
try:
    while rclpy.ok():
        ex.spin_once(timeout_sec=0.1)  # (EventsExecutor.spin() hangs in these rclpy wheels)
except BaseException:
    pass
'''

RELAY = r'''
import os, sys, rclpy
from rclpy.qos import QoSProfile, HistoryPolicy, ReliabilityPolicy, DurabilityPolicy
from rclpy.serialization import serialize_message
from geometry_msgs.msg import PoseStamped
from bihap_msgs.msg import FeedbackCommand
from bihap_common.node_main import make_executor
stream = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                    durability=DurabilityPolicy.VOLATILE)
command = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
role = sys.argv[1]
rclpy.init()
n = rclpy.create_node("bench_floor_" + role)
if role == "pose_to_command":  # the feedback node's topology, no work: a pose in, a command out
    pub = n.create_publisher(FeedbackCommand, "/bench/floor_command", 10)
    ready = serialize_message(FeedbackCommand())
    n.create_subscription(PoseStamped, "/bench/floor_pose", lambda _d: pub.publish(ready), stream, raw=True)
else:                          # the bridge's: a command in, a frame written on a pty
    fd = os.open(sys.argv[2], os.O_WRONLY | os.O_NOCTTY)
    frame = bytes.fromhex(sys.argv[3])
    n.create_subscription(FeedbackCommand, "/bench/floor_command", lambda _d: os.write(fd, frame), command,
                          raw=True)
ex = make_executor("events")
ex.add_node(n)
try:
    while rclpy.ok():
        ex.spin_once(timeout_sec=0.1)
except BaseException:
    pass
'''


def _yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


def _pose(yaw: float) -> PoseStamped:
    m = PoseStamped()
    m.header.frame_id = "world"
    q = _yaw_quat(yaw)
    m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = q
    return m


def _yaw_of(m: PoseStamped) -> float:
    q = m.pose.orientation
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _cpu_seconds(pid: int, task: str | None = None) -> float:
    path = f"/proc/{pid}/stat" if task is None else f"/proc/{pid}/task/{task}/stat"
    fields = Path(path).read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def _thread_cpu(pid: int) -> dict[str, float]:
    out: dict[str, float] = {}
    for task in os.listdir(f"/proc/{pid}/task"):
        try:
            name = Path(f"/proc/{pid}/task/{task}/comm").read_text().strip()
            out[f"{name}:{task}"] = _cpu_seconds(pid, task)
        except OSError:
            pass
    return out


def _pct(values: list[float]) -> dict[str, float]:
    a = np.asarray(values) * 1e3
    return {"n": int(a.size), "p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99))}


class BenchDevice:
    """A device on a pty: the handshake, a device-like stream, time-stamped torque frames."""

    def __init__(self, link: str) -> None:
        self.transport = PtyTransport(link=link)
        self.torque_frames: list[tuple[float, float]] = []  # (monotonic s, torque N*m)
        self.imu_steps: list[tuple[float, float]] = []      # (monotonic s when written, new yaw)
        self.yaw = 0.0
        self._replies: list[p.Message] = []
        self._rx_time = 0.0  # monotonic s at which the bytes being handled were read
        self._seq = p.Sequencer()
        self.sessions = DeviceSessions(DEVICE_ID, None, deliver=self._deliver,
                                       stamp=lambda m: self._seq.stamp(m, int(time.monotonic() * 1e6)),
                                       hangup_idle=False)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bench-device", daemon=True)

    def _deliver(self, msg: p.Message) -> None:
        if isinstance(msg, p.TorqueCommand):  # (time-stamped when its bytes were read: _rx_time)
            self.torque_frames.append((self._rx_time, float(msg.torque)))
        elif isinstance(msg, p.Ping):
            self._replies.append(p.Pong(nonce=msg.nonce, ping_stamp_us=msg.stamp_us))

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.transport.close()

    def _run(self) -> None:
        s, tr = self.sessions, self.transport
        for peer in tr.peers:
            s.open(peer, time.monotonic())
        t0 = time.monotonic()
        k = 0  # 2 kHz ticks: IMU every 10th, motor state every 20th, torque sensor every 4th
        while not self._stop.is_set():
            opened, closed, chunks = tr.poll()
            now = self._rx_time = time.monotonic()
            for peer in opened:
                s.open(peer, now)
            for peer in closed:
                s.close(peer)
            for peer, data in chunks:
                s.receive(peer, data, now)
            s.poll(now)
            out = {peer: s.take_output(peer) for peer in list(s.peers)}
            stream: list[p.Message] = self._replies
            self._replies = []
            step = None
            while t0 + k * 0.0005 <= now:
                if k % 10 == 0:
                    if (k // 10) % 8 == 0:  # a yaw step every 8th IMU sample (40 ms, the pose path's cadence)
                        self.yaw = 0.2 if self.yaw == 0.0 else 0.0
                        step = self.yaw
                    qx, qy, qz, qw = _yaw_quat(self.yaw)
                    stream.append(p.ImuSample(accel_z=9.81, quat_x=qx, quat_y=qy, quat_z=qz, quat_w=qw,
                                              flags=p.IMU_FLAG_QUAT_VALID))
                if k % 20 == 0:
                    stream.append(p.MotorState())
                if k % 4 == 0:
                    stream.append(p.TorqueSensorSample())
                k += 1
            if s.active is not None and stream:
                out.setdefault(s.active, []).extend(
                    self._seq.stamp(m, int(now * 1e6)) for m in stream)
            for peer, msgs in out.items():
                if msgs:
                    tr.send(peer, b"".join(p.encode(m) for m in msgs))
                    if step is not None and peer == s.active:
                        self.imu_steps.append((time.monotonic(), step))
            for peer in s.take_hangups():
                tr.hangup(peer)
                s.close(peer)
            # block on the link until the stream's next tick: a torque frame the bridge writes is
            # read (and time-stamped) when it arrives, as a device's UART interrupt would, not at
            # the next 0.5 ms poll (that polling added 0-0.5 ms to every command path, up to
            # session 15)
            select.select(tr.fds(), [], [], max(0.0, t0 + k * 0.0005 - time.monotonic()))


class Graph:
    """The node processes of the benchmark, on their own ROS domain."""

    def __init__(self, domain: int) -> None:
        self.env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
                    "PYTHONUNBUFFERED": "1"}
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, package: str, executable: str, params: dict) -> subprocess.Popen:
        exe = Path(get_package_prefix(package)) / "lib" / package / executable
        args = [sys.executable, str(exe), "--ros-args"]
        for k, v in params.items():
            args += ["-p", f"{k}:={json.dumps(v) if isinstance(v, (bool, list)) else v}"]
        self.procs[name] = subprocess.Popen(args, env=self.env, stdout=subprocess.DEVNULL,
                                            stderr=subprocess.DEVNULL)
        return self.procs[name]

    def start_echo(self, kind: str) -> None:
        """An echo process spinning ``kind`` (``single``: rclpy.spin's executor; ``events``)."""
        self.procs[f"echo_{kind}"] = subprocess.Popen([sys.executable, "-c", ECHO, kind], env=self.env,
                                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def stop(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in self.procs.values():
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()


def _wait(cond, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise SystemExit(f"bench_loop: {what} did not happen within {timeout} s")
        time.sleep(0.01)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reversals", type=int, default=300, help="samples per path (pose jumps, command flips, IMU steps)")
    ap.add_argument("--event-driven", choices=("true", "false"), default="true", help="feedback_node event_driven")
    ap.add_argument("--rate-hz", type=float, default=25.0, help="feedback_node rate_hz")
    ap.add_argument("--torque-rate-limit", type=float, default=None, help="device_bridge torque_rate_limit (N*m/s)")
    ap.add_argument("--subscribe-all", action="store_true",
                    help="also subscribe the bridge's IMU, torque-sensor and state topics, as a recorder does "
                         "(the bridge skips the IMU and torque-sensor publishes nobody reads)")
    ap.add_argument("--json", type=Path, help="write the results here")
    args = ap.parse_args(argv)
    domain = random.Random(os.getpid()).randrange(120, 200)
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    rclpy.init()
    node = rclpy.create_node("bench_loop")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    spin = threading.Thread(target=ex.spin, daemon=True)
    spin.start()
    graph = Graph(domain)
    tmp = Path(tempfile.mkdtemp(prefix="bench_loop_"))
    device = BenchDevice(str(tmp / "device"))
    device.start()
    results: dict = {"domain": domain, "event_driven": args.event_driven == "true", "rate_hz": args.rate_hz,
                     "node_executor": executor_kind(), "revision": git_revision(),
                     "command": " ".join(["bihap_eval/scripts/bench_loop.py", *(argv if argv is not None else sys.argv[1:])])}
    try:
        # 1. bare hops: rclpy.spin's executor (the reference of every ratio), then the events one
        for kind, key in (("single", "bare_hop"), ("events", "bare_hop_events_executor")):
            results[key] = _pct(_bare_hops(node, graph, kind, args.reversals))
            print(f"[bench] {key}: {results[key]}", flush=True)
        # ... and the floor of the pose -> torque path's topology: the same two hops and the pty
        # write through two relay processes that do no work (events executor, raw messages)
        results["pose_to_torque_frame_floor"] = _pct(_floor(node, graph, args.reversals))
        print(f"[bench] pose -> torque frame floor (two no-work relays): {results['pose_to_torque_frame_floor']}",
              flush=True)

        results["subscribe_all"] = bool(args.subscribe_all)
        if args.subscribe_all:
            from geometry_msgs.msg import WrenchStamped  # noqa: PLC0415 - only for this option
            from sensor_msgs.msg import Imu  # noqa: PLC0415

            from bihap_msgs.msg import DeviceState  # noqa: PLC0415
            for topic, typ in (("/bihap/device/imu", Imu), ("/bihap/device/torque_sensor", WrenchStamped),
                               ("/bihap/device/state", DeviceState)):
                node.create_subscription(typ, topic, lambda _m: None, 10)

        # 2. bridge only: command -> frame ------------------------------------------------
        bridge_params = {"url": str(tmp / "device"), "device_id": DEVICE_ID, "send_config": False}
        if args.torque_rate_limit is not None:
            bridge_params["torque_rate_limit"] = args.torque_rate_limit
        bridge = graph.start("bridge", "bihap_device", "device_bridge", bridge_params)
        cmd_pub = node.create_publisher(FeedbackCommand, "/bihap/feedback/command", 10)
        _wait(lambda: node.count_subscribers("/bihap/feedback/command") > 0 and device.sessions.active is not None,
              30, "bridge connection")
        cpu0 = {"bridge": _cpu_seconds(bridge.pid)}
        threads0 = _thread_cpu(bridge.pid)
        t_cpu0 = time.monotonic()
        flips: list[float] = []
        torque = 0.02
        for _ in range(args.reversals):
            torque = -torque
            cmd = FeedbackCommand()
            cmd.torque = torque
            flips.append(time.monotonic())  # (the message built first, as the bare hop's)
            cmd_pub.publish(cmd)
            time.sleep(0.02)
        time.sleep(0.2)
        results["command_to_frame"] = _pct(_first_change_latencies(flips, device.torque_frames)[0])
        print(f"[bench] command -> frame: {results['command_to_frame']}", flush=True)
        node.destroy_publisher(cmd_pub)

        # 3. feedback + bridge: pose -> torque frame ----------------------------------------
        fb = graph.start("feedback", "bihap_feedback", "feedback_node",
                         {"event_driven": args.event_driven == "true", "rate_hz": args.rate_hz})
        goal_pub = node.create_publisher(PoseStamped, "/bihap/task/goal", GOAL_QOS)
        pose_pub = node.create_publisher(PoseStamped, "/bihap/object/pose", STREAM_QOS)
        _wait(lambda: node.count_subscribers("/bihap/object/pose") > 0, 30, "feedback node discovery")
        goal_pub.publish(_pose(0.0))
        cpu0["feedback"] = _cpu_seconds(fb.pid)
        t_fb0 = time.monotonic()
        jumps: list[float] = []
        yaw = 0.3
        for i in range(args.reversals * 4):
            if i % 4 == 0:
                yaw = -yaw
            msg = _pose(yaw)  # built before the clock is read, as the bare hop's
            if i % 4 == 0:
                jumps.append(time.monotonic())
            pose_pub.publish(msg)
            time.sleep(0.04)
        time.sleep(0.3)
        lat, sign = _first_change_latencies(jumps, device.torque_frames)
        results["pose_to_torque_frame"] = _pct(lat)
        results["reversal_sign_after_first_change"] = _pct(sign)
        print(f"[bench] pose -> torque frame: {results['pose_to_torque_frame']}; "
              f"sign reversal after the first changed frame: {results['reversal_sign_after_first_change']}", flush=True)

        # 4. IMU frame -> EF_t (all along; collected here) -----------------------------------
        ef: list[tuple[float, float]] = []
        node.create_subscription(PoseStamped, "/bihap/end_effect_target",
                                 lambda m: ef.append((time.monotonic(), _yaw_of(m))), STREAM_QOS)
        time.sleep(0.5)
        n_steps0 = len(device.imu_steps)
        # as many samples as the other paths (until session 16: 100, so its p99 was the worst sample)
        _wait(lambda: len(device.imu_steps) >= n_steps0 + args.reversals, 120, "IMU steps")
        results["imu_frame_to_ef_t"] = _pct(_imu_latencies(device.imu_steps[n_steps0:], ef))
        print(f"[bench] IMU frame -> EF_t: {results['imu_frame_to_ef_t']}", flush=True)

        t_end = time.monotonic()
        results["cpu_percent_of_one_core"] = {
            "device_bridge": 100 * (_cpu_seconds(bridge.pid) - cpu0["bridge"]) / (t_end - t_cpu0),
            "feedback_node": 100 * (_cpu_seconds(fb.pid) - cpu0["feedback"]) / (t_end - t_fb0)}
        threads1 = _thread_cpu(bridge.pid)
        results["device_bridge_threads_percent"] = {
            k: round(100 * (v - threads0.get(k, 0.0)) / (t_end - t_cpu0), 2) for k, v in threads1.items()}
        hop50, hop99 = results["bare_hop"]["p50_ms"], results["bare_hop"]["p99_ms"]
        for key in ("command_to_frame", "pose_to_torque_frame", "imu_frame_to_ef_t", "pose_to_torque_frame_floor"):
            r = results[key]
            r["p50_ratio_to_bare_hop"] = r["p50_ms"] / hop50
            r["p99_ratio_to_bare_hop"] = r["p99_ms"] / hop99
        floor, path = results["pose_to_torque_frame_floor"], results["pose_to_torque_frame"]
        path["p50_ratio_to_floor"] = path["p50_ms"] / floor["p50_ms"]
        path["p99_ratio_to_floor"] = path["p99_ms"] / floor["p99_ms"]
    finally:
        graph.stop()
        device.stop()
        ex.shutdown(timeout_sec=2.0)
        spin.join(5.0)
        node.destroy_node()
        rclpy.try_shutdown()
    print(json.dumps(results, indent=2))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    return 0


def _bare_hops(node, graph: Graph, kind: str, n: int) -> list[float]:
    """One-way hops (round trip / 2, s) through an echo process spinning ``kind``."""
    graph.start_echo(kind)
    pongs: dict[int, float] = {}
    ping = node.create_publisher(PoseStamped, f"/bench/ping_{kind}", STREAM_QOS)
    node.create_subscription(PoseStamped, f"/bench/pong_{kind}",
                             lambda m: pongs.setdefault(m.header.stamp.nanosec, time.monotonic()), STREAM_QOS)
    _wait(lambda: node.count_subscribers(f"/bench/ping_{kind}") and node.count_publishers(f"/bench/pong_{kind}"),
          30, f"echo ({kind}) discovery")
    sent: dict[int, float] = {}
    for i in range(1, n + 50):
        m = _pose(0.0)
        m.header.stamp.nanosec = i
        sent[i] = time.monotonic()
        ping.publish(m)
        time.sleep(0.01)
    time.sleep(0.2)
    return [(pongs[i] - sent[i]) / 2 for i in sent if i in pongs and i > 50]


def _floor(node, graph: Graph, n: int) -> list[float]:
    """Pose published -> frame read on a pty through two relay processes that do no work (s)."""
    master, slave = os.openpty()
    tty.setraw(slave)
    arrivals: list[float] = []
    stop = threading.Event()

    def read() -> None:
        while not stop.is_set():
            if select.select([master], [], [], 0.05)[0]:
                os.read(master, 4096)
                arrivals.append(time.monotonic())

    reader = threading.Thread(target=read, name="bench-floor", daemon=True)
    reader.start()
    frame = p.encode(p.TorqueCommand(torque=0.01)).hex()
    for role, extra in (("command_to_frame", [os.ttyname(slave), frame]), ("pose_to_command", [])):
        graph.procs[f"floor_{role}"] = subprocess.Popen([sys.executable, "-c", RELAY, role, *extra], env=graph.env,
                                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    pose_pub = node.create_publisher(PoseStamped, "/bench/floor_pose", STREAM_QOS)
    _wait(lambda: node.count_subscribers("/bench/floor_pose") > 0
          and node.count_subscribers("/bench/floor_command") > 0, 30, "floor relays discovery")
    time.sleep(0.5)  # the relays' own endpoints match each other too
    sent: list[float] = []
    try:
        for _ in range(n + 50):
            msg = _pose(0.3)
            n_before = len(arrivals)
            sent.append(time.monotonic())
            pose_pub.publish(msg)
            time.sleep(0.04)  # the pose path's 25 Hz (an idle core wakes slower after a longer gap)
            if len(arrivals) == n_before:
                sent[-1] = math.nan  # lost (best effort) or late: not a sample
    finally:
        stop.set()
        reader.join(1.0)
        os.close(master)
        os.close(slave)
    return _match_arrivals(sent, arrivals)[50:]


def _match_arrivals(sent: list[float], arrivals: list[float]) -> list[float]:
    """For each send time (NaN: skip), the delay to the first arrival after it (s)."""
    out, j = [], 0
    for s in sent:
        if math.isnan(s):
            continue
        while j < len(arrivals) and arrivals[j] < s:
            j += 1
        if j < len(arrivals):
            out.append(arrivals[j] - s)
            j += 1
    return out


def _first_change_latencies(events: list[float], frames: list[tuple[float, float]]) -> tuple[list[float], list[float]]:
    """For each event time: delay to the first later frame whose torque differs from the frame
    before it, and from there to the first frame whose sign differs from that earlier frame's."""
    t = np.array([f[0] for f in frames])
    tau = np.array([f[1] for f in frames])
    lat, sign = [], []
    for k, e in enumerate(events):
        end = events[k + 1] if k + 1 < len(events) else math.inf
        i = int(np.searchsorted(t, e))
        if i == 0 or i >= t.size:
            continue
        before = tau[i - 1]
        j = i
        while j < t.size and t[j] < end and tau[j] == before:
            j += 1
        if j >= t.size or t[j] >= end:
            continue
        lat.append(t[j] - e)
        m = j
        while m < t.size and t[m] < end and np.sign(tau[m]) == np.sign(before):
            m += 1
        if m < t.size and t[m] < end:
            sign.append(t[m] - t[j])
    return lat, sign


def _imu_latencies(steps: list[tuple[float, float]], ef: list[tuple[float, float]]) -> list[float]:
    """Delay from each yaw step written on the link to the first EF_t showing it (|dyaw| > 0.1)."""
    t = np.array([e[0] for e in ef])
    yaw = np.array([e[1] for e in ef])
    out = []
    for ts, _ in steps:
        i = int(np.searchsorted(t, ts))
        if i == 0 or i >= t.size:
            continue
        j = i
        while j < t.size and abs(yaw[j] - yaw[i - 1]) < 0.1:
            j += 1
        if j < t.size and t[j] - ts < 0.15:
            out.append(t[j] - ts)
    return out


if __name__ == "__main__":
    sys.exit(main())
