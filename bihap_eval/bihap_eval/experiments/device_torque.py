"""Experiment ``device-torque``: the paper's Tables IV and V, both rendering modes, over the ROS graph.

Graph, per rendering mode (``velocity_pid`` = the paper's loop, ``feedforward`` = ours),
in real time (wall clock; every node on system time), on the **paper-calibrated emulated device**
(``device_emulator plant:=paper`` behind the paper's Wi-Fi link delay and jitter,
:mod:`bihap_device.calibration`; the bridge sends that device's voltage and speed limits)::

    experiment process --/bihap/feedback/command (200 Hz)--> device_bridge
        --TorqueCommand frames over a pty--> device_emulator (firmware + flywheel physics,
        rendering_mode) --500 Hz TorqueSensorSample frames--> device_bridge
        --/bihap/device/torque_sensor--> recorder (bag)

The reference publisher lives in the experiment process (a :class:`GraphClient` node):
every 5 ms it publishes ``FeedbackCommand.torque`` = reference(t_stamp - t0) with the
header stamped at that instant ``t_stamp``, so every commanded sample in the bag is
exact at its stamp whatever the scheduling jitter. Before each test it brings the
flywheel's speed target to the centre of the test's speed swing (:func:`swing_centre`;
``tau = J k (w_t - w0)`` from ``/bihap/device/state``, k = 10/s, plus a short zero hold), so
the wheel's speed stays within ±(the swing / 2) as in the in-process experiment (from rest the
A = 0.02 N·m square would need 262 rad/s, beyond any budget); those commands lie outside every
analysis window.

Metrics come **only from the bag** (:mod:`bihap_eval.bags.signals`, header stamps:
``/bihap/feedback/command`` vs ``/bihap/device/torque_sensor``, the bridge's sensor
stamps are device stamps mapped onto the host clock) with :mod:`bihap_eval.metrics`,
over the same window as the in-process experiment (whole reference periods after one
settling period): RMSE (Eq. 7) against the command at the sensor's stamps, zero-order
held (the last command published before each sample: what the device was told; a
square's step sits at the stamp of the first command of the new sign); latency (Eq. 8) from the command's
own samples (:func:`bihap_eval.metrics.phase_lag` with ``t_desired``), positive when
the measurement lags; overshoot (Eq. 9, p_d = A, as the paper defines it) and, beside
it, ``step_overshoot`` (per step, relative to the step's size: the square swings -A ->
+A, i.e. 2A, so this is exactly half of Eq. 9's number for a symmetric response);
rise time (edge -> 90 % of the step, mean over edges).

A test is checked live before the next one starts: when the host stalled in its analysis
window (a command gap over :data:`STALL_RETRY_S`, a sensor sample reaching the experiment
process over :data:`LAG_RETRY_S` late, or under :data:`MIN_SAMPLE_SHARE` of the sensor samples) the
test is repeated, up to :data:`MAX_ATTEMPTS` attempts; the rejected attempts stay in the bag
and in the JSON (``per_test[].rejected``, ``rows[].repeated_for_host_stall``). When every
attempt stalled, the least stalled one is analysed and its stall is named in ``host_stall``.
Gaps over 20 ms are flagged (``command_gap_flag``) either way.

The host-side slew limit of the bridge is raised to 1000 N·m/s for this experiment
(the default 5 N·m/s would turn each 2A square edge into a 4-8 ms ramp, a property of
the bridge's safety limit, not of the device); the |torque| limit stays 0.05 N·m.

``--in-process`` (or ``BIHAP_DEVICE_TORQUE_IN_PROCESS=1``) runs the old path:
:func:`run_device_torque`, the same emulator firmware +
physics driven through the wire protocol faster than real time, no ROS, no bag
(``"over_ros_graph": false``).

Conditions: sine A in {0.015, 0.030} N·m, ω in {8, 16} rad/s; square A in {0.01, 0.02}
N·m, ω = 5 rad/s; 5 tests each of 5 s in the full run, 1 test of 3 s with ``--quick``.
"""
from __future__ import annotations

import dataclasses
import math
import os
import shutil
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bihap_common.stamps import stamp_to_ns
from bihap_device import calibration
from bihap_device import protocol as p
from bihap_device.emulator import DeviceEmulator, EmulatorOptions
from bihap_device.firmware import FirmwareConfig
from bihap_device.link_model import LinkDelay
from bihap_eval import metrics, paper
from bihap_eval.bags.signals import extract_signals, tracking_pairs
from bihap_eval.experiments.cli import Options
from bihap_eval.experiments.tables import fmt_cell, with_interval
from bihap_eval.graph.runner import Graph, GraphClient, NodeSpec, Progress
from bihap_sim.goals import waveform

NAME = "device-torque"
FULL = {"tests": 5, "duration_s": 5.0}
QUICK = {"tests": 1, "duration_s": 3.0}
COMMAND_RATE_HZ = 200.0
SETTLE_PERIODS = 1
#: wheel re-centring between tests: gain (1/s), duration (s), then a zero hold (s)
RECENTRE_GAIN = 10.0
RECENTRE_S = 0.6
RECENTRE_MAX_S = 3.0
WHEEL_START = "each test starts with the wheel at the centre of its speed swing (swing_centre)"
RECENTRE_DONE = 2.0
ZERO_HOLD_S = 0.25
#: host-side slew limit of the bridge in this experiment (N·m/s), see the module docstring
HOST_RATE_LIMIT = 1000.0
FLYWHEEL_J = 4.8e-5  # kg·m², the paper's flywheel (same as the emulator)
MODES = ("velocity_pid", "feedforward")
#: A test is repeated (up to MAX_ATTEMPTS in all) when the host stalled during its analysis window:
#: a command gap over STALL_RETRY_S, a sensor sample that reached the experiment process later than
#: LAG_RETRY_S after its stamp (a stalled emulator or bridge; the bridge's read bursts and the
#: experiment's own executor add ~20 ms on an idle 2-core machine), or fewer than MIN_SAMPLE_SHARE
#: of the 500 Hz sensor samples. Such a window measures the host's scheduler (a stalled pump
#: renders late commands as phase lag), not the device. Every rejected attempt is kept in the JSON
#: (``rejected``) and in the bag.
STALL_RETRY_S = 0.05
LAG_RETRY_S = 0.15
MIN_SAMPLE_SHARE = 0.8
MAX_ATTEMPTS = 3


def _in_process_requested(opts: Options) -> bool:
    return bool(getattr(opts, "in_process", False)) or os.environ.get("BIHAP_DEVICE_TORQUE_IN_PROCESS") == "1" \
        or "--in-process" in tuple(getattr(opts, "argv", ()) or ())


def run(opts: Options) -> dict:
    """Run Tables IV/V (over the ROS graph unless --in-process); the JSON result."""
    if _in_process_requested(opts):
        return run_in_process(opts)
    return run_graph(opts)


# ------------------------------------------------------------------ plan
@dataclass
class TorqueTestPlan:
    """One test: condition, the ROS time (ns) of its reference phase 0, its window (s)."""

    mode: str
    signal: str
    amplitude: float
    omega: float
    index: int
    duration_s: float
    t0_ns: int = 0
    commands: int = 0
    max_gap_s: float = 0.0
    #: live check of the accepted attempt (see :class:`_SensorWatch`)
    live_samples: int = 0
    max_sensor_lag_s: float = 0.0
    attempts: int = 0
    rejected: list[dict] = field(default_factory=list)

    def stall(self) -> str:
        """Why this attempt measures the host rather than the device ('' when it does not)."""
        lo, hi = self.window
        why = []
        if self.max_gap_s > STALL_RETRY_S:
            why.append(f"command gap {self.max_gap_s * 1e3:.0f} ms")
        if self.max_sensor_lag_s > LAG_RETRY_S:
            why.append(f"sensor sample {self.max_sensor_lag_s * 1e3:.0f} ms late")
        if self.live_samples < MIN_SAMPLE_SHARE * 500.0 * (hi - lo):
            why.append(f"{self.live_samples} sensor samples (expected ~{500.0 * (hi - lo):.0f})")
        return ", ".join(why)

    _ATTEMPT_FIELDS = ("t0_ns", "commands", "max_gap_s", "live_samples", "max_sensor_lag_s")

    def reject_attempt(self, why: str) -> None:
        """File the current attempt under ``rejected`` (its facts and why) before a repeat."""
        rec: dict[str, Any] = {k: getattr(self, k) for k in self._ATTEMPT_FIELDS}
        rec["why"] = why
        self.rejected.append(rec)

    def keep_least_stalled(self) -> None:
        """After the last attempt: analyse the attempt the host stalled least in (enough samples
        first, then the smallest command gap / sensor lag); the others stay ``rejected``."""
        lo, hi = self.window
        need = MIN_SAMPLE_SHARE * 500.0 * (hi - lo)
        cur: dict[str, Any] = {k: getattr(self, k) for k in self._ATTEMPT_FIELDS}
        cur["why"] = self.stall()
        allx = [*self.rejected, cur]
        best = min(allx, key=lambda a: (a["live_samples"] < need, max(a["max_gap_s"], a["max_sensor_lag_s"])))
        for k in self._ATTEMPT_FIELDS:
            setattr(self, k, best[k])
        self.rejected = [a for a in allx if a is not best]

    @property
    def window(self) -> tuple[float, float]:
        """Analysis window (s since t0): whole periods after the settling periods."""
        return analysis_window(self.omega, self.duration_s, SETTLE_PERIODS)


def conditions() -> list[tuple[str, float, float]]:
    """(signal, A N·m, ω rad/s) of Tables IV and V."""

    return [("sine", a, w) for a, w in SINE_CONDITIONS] + [("square", a, w) for a, w in SQUARE_CONDITIONS]


def paper_of(signal: str, amplitude: float, omega: float) -> dict:
    """The paper's numbers of one condition."""

    if signal == "sine":
        r = PAPER_TABLE_IV[(amplitude, omega)]
        return {"rmse": r[0], "latency": r[1]}
    r = PAPER_TABLE_V[(amplitude, omega)]
    return {"rmse": r[0], "overshoot": r[1], "rise_time": r[2]}


# ------------------------------------------------------------------ graph
def graph_specs(bag: Path, pty_link: Path, mode_id: int, seed: int) -> list:
    """recorder (first, so it stops last), device_emulator, device_bridge."""

    return [
        NodeSpec("bihap_eval", "recorder", params={
            "output": str(bag), "poll_period": 0.1,
            "topics": ["/bihap/feedback/command", "/bihap/device/torque_sensor", "/bihap/device/state",
                       "/diagnostics"]}),
        NodeSpec("bihap_device", "device_emulator", params={
            "transport": "pty", "pty_link": str(pty_link), "clock": "realtime", "seed": int(seed),
            "torque_sensor": True, "imu_fused": True, "rendering_mode": int(mode_id),
            # the paper-calibrated device behind the paper's Wi-Fi link (bihap_device.calibration)
            "plant": "paper", "link_delay": calibration.WIFI_DELAY_S, "link_jitter": calibration.WIFI_JITTER_S}),
        NodeSpec("bihap_device", "device_bridge", params={
            "url": str(pty_link), "rendering_mode": int(mode_id), "send_config": True,
            "state_rate": 100.0,  # (the wheel-centring loop's input; the bridge's default is 25 Hz)
            "torque_rate_limit": HOST_RATE_LIMIT, "voltage_limit": calibration.PAPER_VOLTAGE_LIMIT,
            "speed_limit": calibration.PAPER_SPEED_LIMIT, "washout_deadband": calibration.PAPER_WASHOUT_DEADBAND}),
    ]


@dataclass
class _DeviceWatch:
    """Latest /bihap/device/state (thread-safe)."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    count: int = 0
    connected: bool = False
    mode: int = -1
    speed_target: float = 0.0
    faults_seen: int = 0
    watchdog_trips: int = 0

    def on_state(self, msg: Any) -> None:
        with self.lock:
            self.count += 1
            self.connected = bool(msg.connected)
            self.mode = int(msg.rendering_mode)
            self.speed_target = float(msg.flywheel_speed_target)
            self.faults_seen |= int(msg.faults)
            self.watchdog_trips = int(msg.watchdog_trips)


class _SensorWatch:
    """Counts /bihap/device/torque_sensor samples stamped inside an armed window and their worst
    delivery lag (receipt ROS time minus header stamp, s): a stalled emulator, bridge or experiment
    process shows here as a late sample, whatever stalled."""

    def __init__(self, clock: Any) -> None:
        self._clock = clock
        self._lock = threading.Lock()
        self._lo = self._hi = 0
        self.count = 0
        self.max_lag_s = 0.0
        self.last_stamp_ns = 0

    def arm(self, lo_ns: int, hi_ns: int) -> None:
        """Start counting samples stamped in [lo_ns, hi_ns) (ROS time, ns)."""
        with self._lock:
            self._lo, self._hi, self.count, self.max_lag_s = int(lo_ns), int(hi_ns), 0, 0.0

    def on_sample(self, msg: Any) -> None:
        stamp = stamp_to_ns(msg.header.stamp)
        now = self._clock.now().nanoseconds
        with self._lock:
            self.last_stamp_ns = max(self.last_stamp_ns, stamp)
            if self._lo <= stamp < self._hi:
                self.count += 1
                self.max_lag_s = max(self.max_lag_s, (now - stamp) * 1e-9)

    def read(self) -> tuple[int, float]:
        """(samples in the window, worst lag s)."""
        with self._lock:
            return self.count, self.max_lag_s


class ReferencePublisher:
    """Publishes FeedbackCommand on /bihap/feedback/command from the experiment process."""

    def __init__(self, client: GraphClient, watch: _DeviceWatch) -> None:
        from geometry_msgs.msg import WrenchStamped  # noqa: PLC0415 - lazy: rclpy-free at import time

        from bihap_msgs.msg import DeviceState, FeedbackCommand  # noqa: PLC0415 - lazy: rclpy-free at import time

        self.client = client
        self.watch = watch
        self._Msg = FeedbackCommand
        self.pub = client.node.create_publisher(FeedbackCommand, "/bihap/feedback/command", 10)
        client.node.create_subscription(DeviceState, "/bihap/device/state", watch.on_state, 10)
        self.sensor = _SensorWatch(client.node.get_clock())
        client.node.create_subscription(WrenchStamped, "/bihap/device/torque_sensor", self.sensor.on_sample, 50)
        self._wake = threading.Event()

    def run_test(self, plan: TorqueTestPlan, graph: Graph) -> None:
        """Stream one test (t0 = now) and check it live: fills the plan's t0, counts and stall facts."""
        lo, hi = plan.window
        t0 = self.now_ns()
        self.sensor.arm(t0 + int(lo * 1e9), t0 + int(hi * 1e9))
        value = (lambda t, pl=plan: reference(pl.signal, pl.amplitude, pl.omega, t))
        plan.t0_ns, plan.commands, plan.max_gap_s = self.stream(value, plan.duration_s, t0_ns=t0, graph=graph)
        # the window's last samples are in flight: wait for a sample stamped past it (bounded)
        end = time.monotonic() + 1.0
        while self.sensor.last_stamp_ns < t0 + int(hi * 1e9) and time.monotonic() < end:
            self._wake.wait(0.01)
        plan.live_samples, plan.max_sensor_lag_s = self.sensor.read()
        plan.attempts += 1

    def now_ns(self) -> int:
        """ROS time (system clock), ns."""
        return int(self.client.node.get_clock().now().nanoseconds)

    def publish(self, stamp_ns: int, torque: float) -> None:
        """One command stamped ``stamp_ns``."""
        msg = self._Msg()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        msg.header.frame_id = "bihap_device"
        msg.torque = float(torque)
        self.pub.publish(msg)

    def stream(self, value_at: Any, duration_s: float, t0_ns: int | None = None,
               graph: Graph = None, until: Any = None, max_s: float = 0.0) -> tuple[int, int, float]:
        """Publish ``value_at(t)`` (t s since t0) at COMMAND_RATE_HZ for ``duration_s``
        (with ``until``: then on until ``until()`` is true, at most ``max_s`` in all).

        Returns (t0_ns, commands published, longest gap between commands, s)."""
        period = 1.0 / COMMAND_RATE_HZ
        t0 = self.now_ns() if t0_ns is None else t0_ns
        n, last, max_gap = 0, None, 0.0
        next_wall = time.monotonic()
        check = time.monotonic()
        while True:
            now = self.now_ns()
            t = (now - t0) * 1e-9
            if t >= duration_s and (until is None or t >= max_s or until()):
                break
            self.publish(now, value_at(t))
            n += 1
            if last is not None:
                max_gap = max(max_gap, (now - last) * 1e-9)
            last = now
            next_wall += period
            delay = next_wall - time.monotonic()
            if delay < -0.05:  # fell far behind (machine load): do not burst to catch up
                next_wall = time.monotonic()
            elif delay > 0:
                self._wake.wait(delay)
            if graph is not None and time.monotonic() - check > 0.5:
                graph.check_alive()
                check = time.monotonic()
        return t0, n, max_gap

    def recentre_wheel(self, graph: Graph, speed_rad_s: float = 0.0) -> None:
        """Drive the firmware's speed target to ``speed_rad_s`` (tau = J k (w_t - w0); at least
        RECENTRE_S, on until |w_t - w0| < RECENTRE_DONE rad/s, at most RECENTRE_MAX_S: the paper
        device slews its torque), then hold zero torque."""
        def error() -> float:
            with self.watch.lock:
                return self.watch.speed_target - speed_rad_s

        def value(_t: float) -> float:
            return recentre_torque(error())

        self.stream(value, RECENTRE_S, graph=graph, until=lambda: abs(error()) < RECENTRE_DONE,
                    max_s=RECENTRE_MAX_S)
        self.stream(lambda _t: 0.0, ZERO_HOLD_S, graph=graph)


def run_mode(mode: str, plans: list[TorqueTestPlan], work: Path, bag: Path, seed: int, quiet: bool,
             prog: Progress, done0: int) -> dict:
    """One graph for one rendering mode; fills the plans' t0_ns; returns run facts."""


    mode_id = {v: k for k, v in MODE_NAMES.items()}[mode]
    if bag.exists():
        shutil.rmtree(bag)
    bag.parent.mkdir(parents=True, exist_ok=True)
    work.mkdir(parents=True, exist_ok=True)
    pty_link = work / "device.pty"
    t_start = time.monotonic()
    watch = _DeviceWatch()
    with Graph(work, verbose=not quiet) as graph:
        graph.start_all(graph_specs(bag, pty_link, mode_id, seed))
        client = GraphClient(f"bihap_experiment_{mode}")
        try:
            ref = ReferencePublisher(client, watch)
            rec = graph.get("recorder")

            def ready() -> bool:
                with watch.lock:
                    return watch.connected and watch.mode == mode_id and watch.count > 5

            graph.wait_until(ready, 60.0, f"device_bridge did not report a connected device in mode {mode}")
            graph.wait_until(lambda: ref.pub.get_subscription_count() >= 2, 30.0,
                             "bridge and recorder did not subscribe /bihap/feedback/command")
            for topic in ("/bihap/feedback/command", "/bihap/device/torque_sensor"):
                rec.wait_for_output(rf"recording {topic} ", timeout=60.0)
            startup = time.monotonic() - t_start
            for n, plan in enumerate(plans):
                while True:
                    graph.wait_until(ready, 60.0, f"device_bridge lost the device in mode {mode}")
                    ref.recentre_wheel(graph, swing_centre(plan.signal, plan.amplitude, plan.omega))
                    ref.run_test(plan, graph)
                    why = plan.stall()
                    if not why:
                        break
                    if plan.attempts >= MAX_ATTEMPTS:
                        plan.keep_least_stalled()
                        break
                    plan.reject_attempt(why)
                    if not quiet:
                        print(f"[{NAME}] {mode} {plan.signal} A={plan.amplitude} ω={plan.omega} test "
                              f"{plan.index + 1}: host stall ({why}); repeating "
                              f"(attempt {plan.attempts + 1} of {MAX_ATTEMPTS})", flush=True)
                prog.update(done0 + n + 1, f"{mode} {plan.signal} A={plan.amplitude} ω={plan.omega} "
                            f"test {plan.index + 1}")
            ref.stream(lambda _t: 0.0, 0.3, graph=graph)  # end on zero
            with watch.lock:
                facts = {"faults_seen": watch.faults_seen, "watchdog_trips": watch.watchdog_trips,
                         "state_messages": watch.count}
        finally:
            client.close()
        codes = graph.stop()
    facts.update({"exit_codes": codes, "startup_s": round(startup, 2),
                  "run_s": round(time.monotonic() - t_start - startup, 2), "bag": str(bag)})
    return facts


# ------------------------------------------------------------------ analysis (bag only)
#: A test whose command stream paused longer than this (s) is flagged (commands_gap_flag).
COMMAND_GAP_FLAG_S = 0.02


def torque_rows_from_bag(bag: Path, plans: list[TorqueTestPlan]) -> list[dict]:
    """Per-test metrics from the bag: the measured torque (header stamps) against the continuous
    reference of the test, and the commands the bag holds in the window (their count and gaps)."""

    sig = extract_signals(bag, names=["torque_command", "torque_measured"])
    pair = tracking_pairs(sig, time_base="header").get("torque")
    if pair is None:
        raise RuntimeError(f"bag {bag} holds no commanded/measured torque pair")
    tm_all, vm_all = pair.t, pair.measured
    td_all = pair.t_desired_own  # command stamps: the count in each window
    out = []
    for plan in plans:
        t0 = plan.t0_ns * 1e-9
        lo, hi = plan.window
        wm = (tm_all >= t0 + lo - 1e-9) & (tm_all < t0 + hi - 1e-9)
        wd = (td_all >= t0 + lo - 1e-9) & (td_all < t0 + hi - 1e-9)
        tm, meas = tm_all[wm], vm_all[wm]
        row: dict[str, Any] = {"mode": plan.mode, "signal": plan.signal, "amplitude": plan.amplitude,
                               "omega": plan.omega, "test": plan.index, "samples": int(tm.size),
                               "commands_in_window": int(np.count_nonzero(wd)),
                               "commands_published": plan.commands,
                               "max_command_gap_s": round(plan.max_gap_s, 4),
                               # a gap in the 200 Hz command stream over 20 ms excites the PID: flagged
                               "command_gap_flag": bool(plan.max_gap_s > COMMAND_GAP_FLAG_S),
                               "command_rate_hz": round(plan.commands / plan.duration_s, 1),
                               "max_sensor_lag_s": round(plan.max_sensor_lag_s, 4),
                               # attempts that the host stalled in (kept in the bag, not in the metrics)
                               "attempts": plan.attempts,
                               "rejected": [{"t0": a["t0_ns"] * 1e-9, "why": a["why"],
                                             "max_command_gap_s": round(a["max_gap_s"], 4),
                                             "max_sensor_lag_s": round(a["max_sensor_lag_s"], 4),
                                             "live_samples": a["live_samples"]} for a in plan.rejected],
                               "host_stall": plan.stall(),
                               "window_s": [lo, hi], "t0": t0}
        expected = (hi - lo) * 500.0
        if tm.size < 0.5 * expected or np.count_nonzero(wd) < 8:
            row["metrics"] = {}
            row["error"] = f"too few samples: {tm.size} sensor (expected ~{expected:.0f}), " \
                           f"{int(np.count_nonzero(wd))} commands"
            out.append(row)
            continue
        # the same estimators as in-process (trial_metrics): against the continuous reference at the
        # sensor's stamps, t0 = the stamp of the test's first command
        rel = tm - t0
        desired = np.array([reference(plan.signal, plan.amplitude, plan.omega, x) for x in rel])
        row["metrics"] = trial_metrics(plan.signal, plan.amplitude,
                                       TrialResult(rel, meas, desired, max_speed=math.nan, saturated=False))
        row["sensor_rate_hz"] = round(float((tm.size - 1) / (tm[-1] - tm[0])), 1) if tm.size > 1 else None
        out.append(row)
    return out


def _mean_of(rows: list[dict], key: str) -> float | None:
    """Mean of the finite ``key`` values of ``rows`` (None when no row has one)."""
    v = [float(r[key]) for r in rows if r.get(key) is not None and math.isfinite(float(r[key]))]
    return float(np.mean(v)) if v else None


def summarize(per_test: list[dict]) -> list[dict]:
    """Table rows: mean (std, 95 % interval) per (mode, condition) beside the paper's numbers and the ratio."""
    rows = []
    for mode in MODES:
        for signal, a, w in conditions():
            rs = [r for r in per_test if r["mode"] == mode and r["signal"] == signal
                  and r["amplitude"] == a and r["omega"] == w and r.get("metrics")]
            if not [r for r in per_test if r["mode"] == mode]:
                continue
            paper = paper_of(signal, a, w)
            keys = rs[0]["metrics"].keys() if rs else paper.keys()
            mean = {k: float(np.nanmean([r["metrics"][k] for r in rs])) if rs else math.nan for k in keys}
            std = {k: float(np.nanstd([r["metrics"][k] for r in rs])) if rs else math.nan for k in keys}
            rows.append({
                "table": "IV" if signal == "sine" else "V", "mode": mode, "signal": signal,
                "amplitude": a, "omega": w, "tests": len(rs), "ours": mean, "std": std, "paper": paper,
                # the 95 % bootstrap interval over tests of each mean, with n (bihap_eval.metrics.mean_interval)
                "ci95": {k: metrics.mean_interval([r["metrics"][k] for r in rs]) for k in keys} if rs else {},
                # what the row measures besides tracking: stalled command streams (over the graph) and
                # the wheel's budget (in-process: share of status periods speed-limited / voltage-saturated)
                "command_gap_flagged": int(sum(bool(r.get("command_gap_flag")) for r in rs)),
                "repeated_for_host_stall": int(sum(len(r.get("rejected", ())) for r in rs)),
                "host_stall_left": int(sum(bool(r.get("host_stall")) for r in rs)),
                "speed_limited_share": _mean_of(rs, "speed_limited_share"),
                "voltage_saturated_share": _mean_of(rs, "voltage_saturated_share"),
                "ratio": {k: (mean[k] / v if k in mean and v and math.isfinite(mean[k]) else None)
                          for k, v in paper.items()},
            })
    return rows


def run_graph(opts: Options) -> dict:
    """The ROS-graph experiment (see the module docstring)."""

    size = dict(QUICK if opts.quick else FULL)
    tests = int(opts.tests or size["tests"])
    duration = float(size["duration_s"])
    seed = 0 if opts.seed is None else int(opts.seed)
    plans = {mode: [TorqueTestPlan(mode, s, a, w, j, duration) for s, a, w in conditions() for j in range(tests)]
             for mode in MODES}
    prog = Progress(NAME, sum(len(p) for p in plans.values()), unit="tests", enabled=not opts.quiet)
    t0 = time.monotonic()
    facts: dict[str, dict] = {}
    per_test: list[dict] = []
    done = 0
    for k, mode in enumerate(MODES):
        bag = opts.out / "bags" / f"device_torque_{mode}"
        facts[mode] = run_mode(mode, plans[mode], opts.out / "device_torque" / mode, bag, seed + k,
                               opts.quiet, prog, done)
        done += len(plans[mode])
        per_test += torque_rows_from_bag(bag, plans[mode])
    prog.update(done, "done", force=True)
    failed = [r for r in per_test if r.get("error")]
    if failed:
        raise RuntimeError(f"{len(failed)} device-torque tests without data, first: {failed[0]['error']}")
    plots = {}
    for r in per_test:
        key = f"{r['signal']} A={r['amplitude']} ω={r['omega']}"
        if r["mode"] == "velocity_pid" and r["test"] == 0 and key in ("sine A=0.015 ω=8.0", "square A=0.01 ω=5.0"):
            plots[key] = _plot(Path(facts["velocity_pid"]["bag"]), r)
    return {
        "experiment": NAME, "tables": ["IV", "V"], "rows": summarize(per_test), "per_test": per_test,
        "plots": plots, "over_ros_graph": True, "clock": "realtime",
        "how": "reference publisher (experiment process, 200 Hz) -> /bihap/feedback/command -> device_bridge "
               "-> pty -> device_emulator (firmware + physics, 1 kHz, real time) -> 500 Hz torque sensor -> "
               "device_bridge -> /bihap/device/torque_sensor; recorder bag per mode; metrics from the bag",
        "metrics_source": "bag: /bihap/feedback/command (header stamps) vs /bihap/device/torque_sensor "
                          "(header stamps = device stamps mapped to the host clock); bihap_eval.metrics",
        "bags": {m: facts[m]["bag"] for m in MODES},
        "graph": {m: {k: v for k, v in facts[m].items() if k != "exit_codes"} for m in MODES},
        "exit_codes": {f"{m}/{k}": v for m in MODES for k, v in facts[m]["exit_codes"].items()},
        "device": calibration.describe(), "wheel_start": WHEEL_START, "host_torque_rate_limit": HOST_RATE_LIMIT,
        "command_rate_hz": COMMAND_RATE_HZ,
        "duration_s": duration, "settle_periods": SETTLE_PERIODS,
        "seed": seed, "quick": bool(opts.quick), "tests_per_row": tests,
        "run_s": round(time.monotonic() - t0, 2),
    }


def _plot(bag: Path, row: dict) -> dict:
    """Desired/measured trace of one test (the paper's Fig. 8), from the bag."""

    pair = tracking_pairs(extract_signals(bag, names=["torque_command", "torque_measured"]))["torque"]
    lo, hi = row["window_s"]
    w = (pair.t >= row["t0"] + lo) & (pair.t < row["t0"] + hi)
    t = pair.t[w][:1500] - row["t0"]
    return {"t": [round(float(x), 4) for x in t],
            "desired": [round(float(x), 6) for x in pair.desired[w][:1500]],
            "measured": [round(float(x), 6) for x in pair.measured[w][:1500]]}


# ------------------------------------------------------------------ in-process core (the emulator, no ROS)
# Reference torque (host) -> TorqueCommand frames (encoded, through the wire protocol) ->
# bihap_device.emulator.DeviceEmulator -> rig torque-sensor frames (500 Hz) -> metrics against
# the reference sampled at the sensor's time stamps. Each test starts with the wheel at the centre
# of its speed swing (``start_speed``, brought there by the host's re-centring loop; the test's
# t = 0 follows a zero hold); the metrics window is a whole number of reference periods (the dominant frequency falls
# on an FFT bin) after ``settle_periods`` periods of settling, the run lasting at most
# ``duration_s``. The host streams commands at ``command_rate_hz`` (zero-order hold), optionally
# delayed by the link model (``link_delay_s``, ``link_jitter_s``). Each square row also has
# ``overshoot_filtered`` (%), the overshoot after a zero-phase 50 Hz low-pass: the raw peak of a
# noisy 500 Hz signal is partly noise.
MODE_NAMES = {p.MODE_VELOCITY_PID: "velocity_pid", p.MODE_FEEDFORWARD: "feedforward"}

SINE_CONDITIONS: tuple[tuple[float, float], ...] = ((0.015, 8.0), (0.015, 16.0), (0.030, 8.0), (0.030, 16.0))
SQUARE_CONDITIONS: tuple[tuple[float, float], ...] = ((0.010, 5.0), (0.020, 5.0))

PAPER_TABLE_IV = paper.TABLE_IV  #: (A, ω) -> (RMSE N·m, latency s)
PAPER_TABLE_V = paper.TABLE_V  #: (A, ω) -> (RMSE N·m, overshoot %, rise time s)
METRICS_SOURCE = "bihap_eval.metrics"


def reference(kind: str, amplitude: float, omega: float, t: float) -> float:
    """Reference torque at time ``t`` (s): 'sine' A sin(ω t) or 'square' A sgn(sin(ω t)), N·m."""
    return amplitude * waveform(kind, omega * t)


@dataclass(frozen=True)
class TrialResult:
    """Samples of one test: sensor time (s), measured and desired torque (N*m)."""

    t: np.ndarray
    measured: np.ndarray
    desired: np.ndarray
    max_speed: float
    saturated: bool
    #: fraction of the device's status periods (10 Hz) with the speed target clamped at the speed limit
    speed_limited_share: float = math.nan
    #: fraction of the status periods with the phase voltage at its limit
    voltage_saturated_share: float = math.nan


def analysis_window(omega: float, duration_s: float, settle_periods: int) -> tuple[float, float]:
    """(start, end) of the metrics window, s: whole periods after the settling periods."""
    period = 2.0 * math.pi / omega
    n = int(math.floor(duration_s / period + 1e-9)) - settle_periods
    if n < 1:
        raise ValueError(f"duration {duration_s} s too short for {settle_periods} settling periods "
                         f"+ 1 period of {period:.3f} s")
    return settle_periods * period, (settle_periods + n) * period


def recentre_torque(speed_error: float) -> float:
    """The host's re-centring law (N·m): tau = J k (w_t - w0), clamped to ±0.04 N·m (the body feels
    -J dw/dt, so a positive torque lowers the wheel's speed target)."""
    return max(-0.04, min(0.04, FLYWHEEL_J * RECENTRE_GAIN * speed_error))


def swing_centre(kind: str, amplitude: float, omega: float, inertia: float = FLYWHEEL_J) -> float:
    """Wheel speed (rad/s) at which a test's speed swing is symmetric about zero.

    The body feels tau = -J dw/dt, so a test that starts with +A drives the wheel negative: a sine
    swings it by 2A/(J ω) (start at +A/(J ω)), a square by A π/(J ω) (start at +A π/(2 J ω)). From
    rest the wheel would need twice the speed (and back-EMF) the test itself asks for."""
    if kind == "sine":
        return amplitude / (inertia * omega)
    return amplitude * math.pi / (2.0 * inertia * omega)


def run_trial(kind: str, amplitude: float, omega: float, mode: int, *, seed: int = 0,
              duration_s: float = 5.0, settle_periods: int = 1, command_rate_hz: float = 200.0,
              link_delay_s: float = 0.0, link_jitter_s: float = 0.0, start_speed: float | None = None,
              options: EmulatorOptions | None = None) -> TrialResult:
    """One test: stream the reference to a fresh emulator and record its torque sensor
    over the analysis window (see :func:`analysis_window`). Commands reach the device through
    :class:`bihap_device.link_model.LinkDelay` (``link_delay_s``, ``link_jitter_s``; seeded by ``seed``).

    ``start_speed`` (rad/s): first bring the wheel's speed target there with the host's
    re-centring loop (tau = J k (w_t - w0) from the device's MotorState, as over the graph),
    hold zero torque for ZERO_HOLD_S, then start the test (its t = 0); None: the test starts at
    device time 0 with the wheel at rest."""
    start, duration_s = analysis_window(omega, duration_s, settle_periods)
    if options is None:  # the mode's own default gains
        base = EmulatorOptions(config=FirmwareConfig.for_mode(mode))
        config = base.config
    else:  # the caller's gains, in this mode
        base = options
        config = dataclasses.replace(base.config, mode=mode)
    emu = DeviceEmulator(dataclasses.replace(base, config=config, torque_sensor=True), seed=seed)
    sequencer = p.Sequencer()
    link = LinkDelay(link_delay_s, link_jitter_s, seed=seed)
    decoder = p.StreamDecoder(accept=p.DEVICE_TO_HOST)
    period = 1.0 / command_rate_hz
    pending: list[tuple[float, bytes]] = []  # (arrival time, frame)
    ts: list[float] = []
    meas: list[float] = []
    max_speed = 0.0
    saturated = False
    statuses = speed_limited = voltage_saturated = 0
    # host phases: "centre" (re-centring loop), "hold" (zero torque), "test" (the reference from t0)
    phase, t0, phase_start, w_target = ("test", 0.0, 0.0, 0.0) if start_speed is None else ("centre", 0.0, 0.0, 0.0)
    k = 0
    while True:
        t_send = k * period
        if phase == "centre" and t_send - phase_start >= RECENTRE_S and \
                (abs(w_target - start_speed) < RECENTRE_DONE or t_send - phase_start >= RECENTRE_MAX_S):
            phase, phase_start = "hold", t_send
        if phase == "hold" and t_send - phase_start >= ZERO_HOLD_S:
            phase, t0 = "test", t_send
        if phase == "test" and t_send - t0 >= duration_s:
            break
        if phase == "centre":
            tau = recentre_torque(w_target - start_speed)
        elif phase == "hold":
            tau = 0.0
        else:
            tau = reference(kind, amplitude, omega, t_send - t0)
        frame = p.encode(sequencer.stamp(p.TorqueCommand(torque=tau), t_send * 1e6))
        pending.append((link.arrival(t_send), frame))
        t_next = (k + 1) * period
        k += 1
        while True:
            # a frame acts at the first firmware tick at or after its arrival
            tick = round(emu.time / emu.dt)
            due = [f for f in pending if math.ceil(f[0] / emu.dt - 1e-6) <= tick]
            for f in due:
                emu.receive(f[1])
                pending.remove(f)
            upcoming = [math.ceil(f[0] / emu.dt - 1e-6) * emu.dt for f in pending]
            upcoming = [x for x in upcoming if x < t_next]
            stop = min(upcoming) if upcoming else t_next
            emu.advance_to(stop)
            if stop >= t_next - 1e-12:
                break
        in_test = phase == "test"
        for msg in decoder.feed(emu.read()):
            if isinstance(msg, p.TorqueSensorSample):
                if in_test:  # (stamps before t0 fall out of the window below)
                    ts.append(msg.stamp - t0)
                    meas.append(msg.torque_z)
            elif isinstance(msg, p.MotorState):
                w_target = msg.speed_target
                if in_test:
                    max_speed = max(max_speed, abs(msg.speed))
            elif isinstance(msg, p.Status) and in_test:
                saturated |= bool(msg.faults & (p.FAULT_BITS["SPEED_LIMIT"] | p.FAULT_BITS["VOLTAGE_SAT"]))
                statuses += 1
                speed_limited += bool(msg.faults & p.FAULT_BITS["SPEED_LIMIT"])
                voltage_saturated += bool(msg.faults & p.FAULT_BITS["VOLTAGE_SAT"])
    t = np.asarray(ts)
    keep = (t >= start - 1e-9) & (t < duration_s - 1e-9)
    t = t[keep]
    desired = np.array([reference(kind, amplitude, omega, x) for x in t])
    return TrialResult(t, np.asarray(meas)[keep], desired, max_speed, saturated,
                       speed_limited / statuses if statuses else math.nan,
                       voltage_saturated / statuses if statuses else math.nan)


def trial_metrics(kind: str, amplitude: float, trial: TrialResult) -> dict[str, float]:
    """The paper's metrics of one test (Table IV for sines, Table V for squares), + latency for both.

    The one estimator of every metric, in-process and over the graph: ``trial.desired`` is the
    continuous reference at the sensor's sample times; RMSE (Eq. 7), latency = the phase lag at
    the dominant frequency (Eq. 8), for sines the zero-crossing pure delay, and for squares Eq. 9's
    overshoot on the whole record, the per-step overshoot relative to each step's size, the rise
    time and the 10 % / 50 % pure delays from the reference edges.
    """
    out = {
        "rmse": metrics.rmse(trial.measured, trial.desired),
        "latency": metrics.latency(trial.t, trial.measured, trial.desired),
    }
    if kind == "sine":  # the pure delay beside Eq. 8's phase lag, on the 50 Hz zero-phase low-passed signal
        out["crossing_delay"] = metrics.crossing_delay(trial.t, zero_phase_lowpass(trial.t, trial.measured),
                                                       trial.desired)
    if kind == "square":
        out["overshoot"] = metrics.overshoot(trial.measured, amplitude)
        out["step_overshoot"] = metrics.step_overshoot(trial.measured, trial.desired)
        out["rise_time"] = metrics.rise_time(trial.t, trial.measured, trial.desired)
        out.update(metrics.edge_delays(trial.t, trial.measured, trial.desired))  # pure delay, beside Eq. 8
        out["overshoot_filtered"] = metrics.overshoot(zero_phase_lowpass(trial.t, trial.measured), amplitude)
    return out


def zero_phase_lowpass(t: np.ndarray, x: np.ndarray, cutoff_hz: float = 50.0) -> np.ndarray:
    """4th-order Butterworth low-pass applied forward and backward (no delay)."""
    from scipy.signal import butter, sosfiltfilt  # noqa: PLC0415 - lazy: scipy is slow to import

    fs = 1.0 / float(np.mean(np.diff(t)))
    sos = butter(4, cutoff_hz, fs=fs, output="sos")
    return sosfiltfilt(sos, x)


def run_device_torque(modes: Iterable[int] = (p.MODE_VELOCITY_PID, p.MODE_FEEDFORWARD), tests: int = 5,
                      seed: int = 0, *, duration_s: float = 5.0, settle_periods: int = 1,
                      command_rate_hz: float = 200.0,
                      link_delay_s: float = 0.0, link_jitter_s: float = 0.0, centre_wheel: bool = True,
                      options: EmulatorOptions | None = None,
                      conditions: Iterable[tuple[str, float, float]] | None = None) -> list[dict]:
    """Run every condition x mode x test; one dict per test (JSON-ready).

    Row keys: table ('IV'|'V'), signal ('sine'|'square'), amplitude (N*m), omega (rad/s),
    mode (name), mode_id, test, seed, metrics (rmse N*m, latency s; overshoot %, rise_time s
    for squares), paper (the paper's numbers for that condition), max_speed (rad/s),
    saturated (the device reported speed/voltage saturation), speed_limited_share and
    voltage_saturated_share (fractions of its 10 Hz status periods), samples, metrics_source.
    """
    if conditions is None:
        conditions = [("sine", a, w) for a, w in SINE_CONDITIONS] + \
                     [("square", a, w) for a, w in SQUARE_CONDITIONS]
    rows: list[dict] = []
    for mode in modes:
        if mode not in MODE_NAMES:
            raise ValueError(f"unknown rendering mode {mode}")
        for kind, amplitude, omega in conditions:
            for test in range(tests):
                s = seed * 1000 + test
                trial = run_trial(kind, amplitude, omega, mode, seed=s, duration_s=duration_s,
                                  start_speed=swing_centre(kind, amplitude, omega) if centre_wheel else None,
                                  settle_periods=settle_periods, command_rate_hz=command_rate_hz,
                                  link_delay_s=link_delay_s, link_jitter_s=link_jitter_s, options=options)
                if kind == "sine":
                    ref = PAPER_TABLE_IV.get((amplitude, omega))
                    paper_row = None if ref is None else {"rmse": ref[0], "latency": ref[1]}
                else:
                    ref = PAPER_TABLE_V.get((amplitude, omega))
                    paper_row = None if ref is None else {"rmse": ref[0], "overshoot": ref[1], "rise_time": ref[2]}
                rows.append({
                    "experiment": "device-torque", "table": "IV" if kind == "sine" else "V",
                    "signal": kind, "amplitude": amplitude, "omega": omega,
                    "mode": MODE_NAMES[mode], "mode_id": mode, "test": test, "seed": s,
                    "metrics": trial_metrics(kind, amplitude, trial), "paper": paper_row,
                    "max_speed": trial.max_speed, "saturated": trial.saturated,
                    "speed_limited_share": trial.speed_limited_share,
                    "voltage_saturated_share": trial.voltage_saturated_share,
                    "samples": int(trial.t.size), "duration_s": duration_s,
                    "window_s": [float(trial.t[0]), float(trial.t[-1])] if trial.t.size else None,
                    "settle_periods": settle_periods,
                    "command_rate_hz": command_rate_hz, "link_delay_s": link_delay_s, "link_jitter_s": link_jitter_s,
                    "metrics_source": METRICS_SOURCE,
                })
    return rows


# ------------------------------------------------------------------ in-process experiment
def run_in_process(opts: Options) -> dict:
    """Tables IV/V with the in-process emulator (no ROS, no bag)."""

    tests = int(opts.tests or (QUICK if opts.quick else FULL)["tests"])
    seed = 0 if opts.seed is None else int(opts.seed)
    modes = (p.MODE_VELOCITY_PID, p.MODE_FEEDFORWARD)
    prog = Progress(NAME, len(modes) * len(conditions()) * tests, unit="tests", enabled=not opts.quiet)
    per_test: list[dict] = []
    t0 = time.monotonic()
    done = 0
    for mode in modes:
        for cond in conditions():
            per_test += run_device_torque((mode,), tests, seed, conditions=[cond],
                                          options=calibration.paper_emulator_options(mode),
                                          link_delay_s=calibration.WIFI_DELAY_S,
                                          link_jitter_s=calibration.WIFI_JITTER_S)
            done += tests
            prog.update(done, f"{MODE_NAMES[mode]} {cond[0]} A={cond[1]} ω={cond[2]}")
    prog.update(done, "done", force=True)
    rows = summarize(per_test)  # the same table rows as over the graph
    plots = {}
    for kind, a, w in (("sine", 0.015, 8.0), ("square", 0.010, 5.0)):
        tr = run_trial(kind, a, w, p.MODE_VELOCITY_PID, seed=seed * 1000, start_speed=swing_centre(kind, a, w),
                       options=calibration.paper_emulator_options(p.MODE_VELOCITY_PID),
                       link_delay_s=calibration.WIFI_DELAY_S, link_jitter_s=calibration.WIFI_JITTER_S)
        n = min(tr.t.size, 1500)
        plots[f"{kind} A={a} ω={w}"] = {"t": [round(float(x), 4) for x in tr.t[:n]],
                                        "desired": [round(float(x), 6) for x in tr.desired[:n]],
                                        "measured": [round(float(x), 6) for x in tr.measured[:n]]}
    return {
        "experiment": NAME, "tables": ["IV", "V"], "rows": rows, "per_test": per_test, "plots": plots,
        "over_ros_graph": False,
        "how": "in-process: bihap_eval.experiments.device_torque.run_device_torque (emulator firmware + physics "
               "through the wire protocol; 500 Hz torque sensor); no bag",
        "metrics_source": METRICS_SOURCE, "seed": seed, "quick": bool(opts.quick), "tests_per_row": tests,
        "device": calibration.describe(), "wheel_start": WHEEL_START, "run_s": round(time.monotonic() - t0, 2),
    }


# ------------------------------------------------------------------ tables
def _budget(row: dict) -> str:
    sl, vs = row.get("speed_limited_share"), row.get("voltage_saturated_share")
    return "–" if sl is None or vs is None else f"{sl:.0%} / {vs:.0%}"


def table_lines(result: dict) -> list[str]:
    """Markdown tables per mode (emulated device: the JSON's ``device`` says which)."""
    lines = []
    dev = result.get("device") or {}
    names = {"rmse": "RMSE (N·m)", "latency": "phase lag, Eq. 8 (s)", "overshoot": "overshoot, Eq. 9 (%)",
             "rise_time": "rise time (s)"}
    for table, keys in (("IV", ("rmse", "latency")), ("V", ("rmse", "overshoot", "rise_time"))):
        rows = [r for r in result["rows"] if r["table"] == table]
        if not rows:
            continue
        head = " | ".join(f"{names[k]} ours [95 % CI] | paper | ratio" for k in keys)
        extra = (" step OS ours (%) | pure delay 10 / 50 % (s) |" if table == "V"
                 else " pure delay, zero crossings (s) |")
        lines += [f"Table {table} ({rows[0]['signal']}; **emulated device**"
                  + (f", {dev['plant']}" if dev.get("plant") else "")
                  + f"; over the ROS graph: {result['over_ros_graph']}; budget: share of the device's status "
                  "periods speed-limited / voltage-saturated; gaps: tests whose command stream paused > 20 ms; "
                  "repeats: tests repeated for a host stall)", "",
                  f"| mode | A (N·m) | ω (rad/s) | {head} |{extra} tests | budget | gaps | repeats |",
                  "|---|---|---|" + "---|" * (3 * len(keys)) + ("---|---|" if table == "V" else "---|")
                  + "---|---|---|---|"]
        for r in rows:
            cells = []
            for k in keys:
                cells += [with_interval(r["ours"].get(k), (r.get("ci95") or {}).get(k)), fmt_cell(r["paper"].get(k)),
                          fmt_cell(r["ratio"].get(k), 2)]
            if table == "V":
                cells += [fmt_cell(r["ours"].get("step_overshoot"), 2),
                          f"{fmt_cell(r['ours'].get('delay_10'))} / {fmt_cell(r['ours'].get('delay_50'))}"]
            else:
                cells += [with_interval(r["ours"].get("crossing_delay"), (r.get("ci95") or {}).get("crossing_delay"))]
            lines.append(f"| {r['mode']} | {r['amplitude']:g} | {r['omega']:g} | " + " | ".join(cells)
                         + f" | {r['tests']} | {_budget(r)} | {r.get('command_gap_flagged', '–')} |"
                         + f" {r.get('repeated_for_host_stall', '–')} |")
        lines.append("")
    return lines


__all__ = ["MODE_NAMES", "NAME", "PAPER_TABLE_IV", "PAPER_TABLE_V", "SINE_CONDITIONS", "SQUARE_CONDITIONS",
           "ReferencePublisher", "TorqueTestPlan", "TrialResult", "torque_rows_from_bag", "analysis_window",
           "conditions",
           "graph_specs", "reference", "run", "run_device_torque", "run_graph", "run_in_process", "run_trial",
           "summarize", "table_lines", "trial_metrics"]
