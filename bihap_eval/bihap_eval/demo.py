"""``./bihap demo``: run the part of the Bi-Hap closed loop that exists, record it, report.

For now the graph is the end-effect-target source: ``bihap_eval/reference_generator``
publishes EF_t (the paper's sine/square goal) on ``/bihap/end_effect_target``, and
``bihap_eval/recorder`` (when available) records the run to an MCAP rosbag2. The demo
subscribes to EF_t itself, prints progress, and writes to ``DIR`` (default ``out/demo``):

``reference.csv``  every received target: stamp, t, yaw, formula value, receive latency
``reference.png``  yaw over time against the formula
``report.md``      what ran, the numbers, and what is not part of the loop yet
``logs/``          each node process's output
``bag/``           the MCAP bag (if the recorder ran)

Every node runs as its own process, found through the ament index like ``ros2 run``.
"""
from __future__ import annotations

import argparse
import csv
import math
import os
import signal
import statistics
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bihap_eval.reference import (TIME_BASES, WAVEFORMS, ReferenceConfig, quaternion_to_yaw,
                                  reference_yaw)

TOPIC = "/bihap/end_effect_target"


@dataclass
class Sample:
    """One received EF_t message."""

    stamp: float  #: header stamp (s, node clock)
    yaw: float  #: rad
    received: float  #: wall time of receipt (s)


@dataclass
class Proc:
    """A node process started by the demo."""

    name: str
    popen: subprocess.Popen
    log: Path
    returncode: int | None = None


@dataclass
class DemoResult:
    """What the demo measured (also the content of report.md)."""

    config: ReferenceConfig
    rate: float
    origin: float
    samples: list[Sample] = field(default_factory=list)
    procs: list[Proc] = field(default_factory=list)
    bag: Path | None = None

    @property
    def errors(self) -> list[float]:
        """|yaw - θ(stamp - origin)| per sample (rad); the wrap of the quaternion is undone."""
        out = []
        for s in self.samples:
            expected = reference_yaw(s.stamp - self.origin, self.config)
            out.append(abs(math.remainder(s.yaw - expected, 2 * math.pi)))
        return out

    @property
    def latencies(self) -> list[float]:
        """Receive time minus stamp (s): publish-to-receive delay through DDS."""
        return [s.received - s.stamp for s in self.samples]


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """Command-line options of the demo."""
    ap = argparse.ArgumentParser(prog="bihap demo", description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default out/demo)")
    ap.add_argument("--duration", type=float, default=5.0, help="seconds of data to record (default 5)")
    ap.add_argument("--waveform", choices=WAVEFORMS, default="sine")
    ap.add_argument("--amplitude", type=float, default=0.25, help="A (rad)")
    ap.add_argument("--omega", type=float, default=0.1, help="ω (rad per step, or rad/s)")
    ap.add_argument("--time-base", choices=TIME_BASES, default="step",
                    help="step: ω per control step of 0.04 s (default); second: ω in rad/s")
    ap.add_argument("--rate", type=float, default=25.0, help="EF_t rate (Hz)")
    ap.add_argument("--no-bag", action="store_true", help="do not record an MCAP bag")
    ap.add_argument("--startup-timeout", type=float, default=30.0,
                    help="seconds to wait for the first message")
    return ap.parse_args(argv)


def _start(name: str, package: str, executable: str, ros_args: list[str], logdir: Path) -> Proc:
    """Start ``package``'s ``executable`` as a process (ament index lookup)."""
    from bihap_eval.cli import resolve_executable

    path = resolve_executable(package, executable)
    log = logdir / f"{name}.log"
    fh = open(log, "wb")  # noqa: SIM115 - closed when the process ends (child keeps its copy)
    popen = subprocess.Popen([str(path), "--ros-args", *ros_args], stdout=fh,
                             stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                             env={**os.environ, "PYTHONUNBUFFERED": "1"}, start_new_session=True)
    fh.close()
    return Proc(name, popen, log)


def _stop(proc: Proc, timeout: float = 10.0) -> int:
    """SIGINT, then SIGTERM/SIGKILL if it does not exit; the exit code."""
    if proc.popen.poll() is None:
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            proc.popen.send_signal(sig)
            try:
                proc.popen.wait(timeout=timeout if sig == signal.SIGINT else 5.0)
                break
            except subprocess.TimeoutExpired:
                continue
    proc.returncode = proc.popen.wait()
    return proc.returncode


def run_demo(args: argparse.Namespace) -> DemoResult:
    """Start the graph, collect ``args.duration`` s of EF_t, stop everything."""
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    config = ReferenceConfig(waveform=args.waveform, amplitude=args.amplitude, omega=args.omega,
                             time_base=args.time_base)
    out: Path = args.out
    logdir = out / "logs"
    logdir.mkdir(parents=True, exist_ok=True)
    origin = time.time()
    result = DemoResult(config, float(args.rate), origin)

    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("bihap_demo", context=context)
    lock = threading.Lock()
    got_first = threading.Event()

    def on_target(msg: PoseStamped) -> None:
        q = msg.pose.orientation
        sample = Sample(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9,
                        quaternion_to_yaw(q.x, q.y, q.z, q.w), time.time())
        with lock:
            result.samples.append(sample)
        got_first.set()

    node.create_subscription(PoseStamped, TOPIC, on_target, 50)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)

    def spin() -> None:
        try:
            executor.spin()
        except ExternalShutdownException:
            pass

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    try:
        if not args.no_bag:
            bag = out / "bag"
            if bag.exists():
                import shutil

                shutil.rmtree(bag)
            try:
                result.procs.append(_start("recorder", "bihap_eval", "recorder",
                                           ["-p", f"output:={bag}"], logdir))
                result.bag = bag
            except Exception as exc:  # noqa: BLE001 - the demo goes on without a bag
                print(f"  (no bag: {exc})")
        params = [f"waveform:={config.waveform}", f"amplitude:={config.amplitude!r}",
                  f"omega:={config.omega!r}", f"time_base:={config.time_base}",
                  f"rate:={float(args.rate)!r}", f"time_origin:={origin!r}"]
        ros_args = [a for p in params for a in ("-p", p)]
        result.procs.append(_start("reference_generator", "bihap_eval", "reference_generator",
                                   ros_args, logdir))
        print(f"bihap demo: reference_generator publishing {config.describe()} at "
              f"{args.rate:g} Hz on {TOPIC}")
        if not got_first.wait(args.startup_timeout):
            raise RuntimeError(f"no message on {TOPIC} within {args.startup_timeout:g} s "
                               f"(see {logdir})")
        t_start = time.monotonic()
        next_print = 1.0
        wake = threading.Event()
        while (elapsed := time.monotonic() - t_start) < args.duration:
            for p in result.procs:
                if p.popen.poll() is not None:
                    raise RuntimeError(f"{p.name} exited early ({p.popen.returncode}); see {p.log}")
            if elapsed >= next_print:
                with lock:
                    n, last = len(result.samples), result.samples[-1]
                print(f"  t={elapsed:4.1f} s  {n:5d} targets  EF_t yaw={last.yaw:+.4f} rad")
                next_print += 1.0
            wake.wait(0.05)
    finally:
        for p in reversed(result.procs):
            _stop(p)
        executor.shutdown(timeout_sec=5.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        spinner.join(timeout=5.0)
    return result


def write_outputs(result: DemoResult, out: Path) -> Path:
    """reference.csv, reference.png and report.md; returns the report path."""
    out.mkdir(parents=True, exist_ok=True)
    errors, lat = result.errors, result.latencies
    with open(out / "reference.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["stamp_s", "t_s", "yaw_rad", "formula_rad", "latency_s"])
        for s, _e, la in zip(result.samples, errors, lat):
            w.writerow([f"{s.stamp:.9f}", f"{s.stamp - result.origin:.6f}", f"{s.yaw:.12f}",
                        f"{reference_yaw(s.stamp - result.origin, result.config):.12f}", f"{la:.6f}"])
    plot = None
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        import numpy as np

        t = np.array([s.stamp - result.origin for s in result.samples])
        fig, ax = plt.subplots(figsize=(8, 3.2), dpi=100)
        if len(t):
            tt = np.linspace(t.min(), t.max(), 1000)
            ax.plot(tt, reference_yaw(tt, result.config), lw=1, color="0.6", label="formula θ(t)")
        ax.plot(t, [s.yaw for s in result.samples], ".", ms=3, label="received EF_t yaw")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("yaw (rad)")
        ax.set_title(result.config.describe())
        ax.legend(loc="upper right", fontsize=8)
        fig.tight_layout()
        fig.savefig(out / "reference.png")
        plt.close(fig)
        plot = "reference.png"
    except Exception as exc:  # noqa: BLE001 - the report says so
        plot = f"(no plot: {exc})"

    n = len(result.samples)
    span = result.samples[-1].stamp - result.samples[0].stamp if n > 1 else 0.0
    rate = (n - 1) / span if span > 0 else float("nan")
    lines = [
        "# Bi-Hap demo report",
        "",
        f"Date: {time.strftime('%Y-%m-%d %H:%M:%S')}; ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}.",
        "",
        "## What ran",
        "",
        "| node | exit code | log |",
        "|---|---|---|",
        *[f"| bihap_eval/{p.name} | {p.returncode} | logs/{p.log.name} |" for p in result.procs],
        "",
        "The closed loop is not complete in this demo yet: the simulator, policy, feedback",
        "and device nodes are not started by it. What runs is the end-effect-target source",
        f"(`{TOPIC}`), with the demo itself as the subscriber.",
        "",
        "## End-effect target",
        "",
        f"- reference: {result.config.describe()} (time base: **{result.config.time_base}**)",
        f"- messages received: {n} over {span:.2f} s of stamps; rate {rate:.2f} Hz "
        f"(set {result.rate:g} Hz)",
    ]
    if errors:
        lines.append(f"- max |received yaw − formula at the stamp|: {max(errors):.3e} rad")
    if lat:
        lat_sorted = sorted(lat)
        p95 = lat_sorted[min(len(lat_sorted) - 1, int(0.95 * len(lat_sorted)))]
        lines.append(f"- publish→receive latency: median {statistics.median(lat) * 1e3:.2f} ms, "
                     f"95th percentile {p95 * 1e3:.2f} ms, max {max(lat) * 1e3:.2f} ms")
    lines += [
        "",
        f"Plot: {plot}",
        "",
        f"Data: reference.csv; bag: {'bag/ (MCAP rosbag2)' if result.bag and result.bag.exists() else 'none'}",
        "",
    ]
    report = out / "report.md"
    report.write_text("\n".join(lines))
    return report


def main(argv: list[str] | None = None) -> int:
    """Run the demo; exit 0 when every node ran and stopped cleanly."""
    args = parse_args(argv)
    if not (args.duration > 0 and math.isfinite(args.duration)):
        print("bihap demo: --duration must be a positive number of seconds", file=sys.stderr)
        return 2
    try:
        ReferenceConfig(waveform=args.waveform, amplitude=args.amplitude, omega=args.omega,
                        time_base=args.time_base)
    except ValueError as exc:
        print(f"bihap demo: {exc}", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    try:
        result = run_demo(args)
    except RuntimeError as exc:
        print(f"bihap demo: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("bihap demo: interrupted", file=sys.stderr)
        return 130
    report = write_outputs(result, args.out)
    bad = [p for p in result.procs if p.returncode != 0]
    print(f"bihap demo: {len(result.samples)} targets recorded in {time.monotonic() - t0:.1f} s; "
          f"max formula error {max(result.errors, default=float('nan')):.1e} rad")
    print(f"bihap demo: report {report}")
    for p in bad:
        print(f"bihap demo: {p.name} exited with {p.returncode} (see {p.log})", file=sys.stderr)
    return 1 if bad or not result.samples else 0


if __name__ == "__main__":
    sys.exit(main())


__all__: list[Any] = ["main", "run_demo", "write_outputs", "DemoResult", "Sample"]
