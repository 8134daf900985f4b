#!/usr/bin/env python3
"""Benchmark of the operator station: page input -> EF_t on the topic, and the station's CPU.

    ./bihap python bihap_eval/scripts/bench_station.py [--inputs 500] [--rate 50] [--display-rate 30]

Starts ``operator_station`` as its own process (loopback, ``target_rate:=0`` so that every
EF_t on the topic answers one input), plays the rest of the graph from this process
(object pose, goal, score, feedback state and command at 25 Hz, as the real graph
sends them), and

1. latency: a page (:class:`bihap_eval.station.client.StationClient`, a WebSocket on
   localhost) sends ``--inputs`` inputs at ``--rate`` Hz, each with its own yaw; the time
   from handing the message to the socket to receiving that yaw on
   ``/bihap/end_effect_target`` in this process (one clock) is one sample: p50/p90/p99/max;
2. CPU: the station process's user+system time (``/proc/PID/stat``) over ``--cpu-window``
   s, with no page, with one page and with three pages at ``--display-rate`` Hz, in % of
   one core.

Prints the numbers (and the machine's load, since both depend on it). Targets: p99 <= 20 ms.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from bihap_eval.graph.runner import Graph, GraphClient, NodeSpec
from bihap_eval.station.client import StationClient


def cpu_seconds(pid: int) -> float:
    """user + system CPU time of a process (s)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", type=int, default=500)
    ap.add_argument("--rate", type=float, default=50.0, help="page inputs per second")
    ap.add_argument("--display-rate", type=float, default=30.0)
    ap.add_argument("--cpu-window", type=float, default=10.0)
    args = ap.parse_args(argv)

    from geometry_msgs.msg import PoseStamped  # noqa: PLC0415 - lazy: rclpy-free at import time
    from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: PLC0415 - lazy: rclpy-free at import time

    from bihap_msgs.msg import FeedbackCommand, FeedbackState, GameScore  # noqa: PLC0415 - lazy: rclpy-free at import time


    work = Path(tempfile.mkdtemp(prefix="bench_station_"))
    with Graph(work, verbose=False) as graph:
        proc = graph.start(NodeSpec("bihap_eval", "operator_station", params={
            "port": 0, "target_rate": 0.0, "display_rate": float(args.display_rate), "study_dir": str(work / "study"),
            "input_rate_limit": 1000.0, "input_burst": 100}))
        url = proc.wait_for_output(r"serving (http://\S+/)", 60.0).group(1)
        client = GraphClient("bench_station")
        node = client.node
        received: dict[float, float] = {}
        got = threading.Condition()

        def on_target(msg: PoseStamped) -> None:
            t = time.monotonic()
            q = msg.pose.orientation
            yaw = round(math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z)), 6)
            with got:
                received.setdefault(yaw, t)
                got.notify_all()

        sub = node.create_subscription(PoseStamped, "/bihap/end_effect_target", on_target,
                                       QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        pubs = {"pose": node.create_publisher(PoseStamped, "/bihap/object/pose", 10),
                "goal": node.create_publisher(PoseStamped, "/bihap/task/goal", 10),
                "score": node.create_publisher(GameScore, "/bihap/game/score", 10),
                "fs": node.create_publisher(FeedbackState, "/bihap/feedback/state", 10),
                "fc": node.create_publisher(FeedbackCommand, "/bihap/feedback/command", 10)}
        stop = threading.Event()

        def graph_traffic() -> None:   # the rest of the game's topics at 25 Hz
            k = 0
            while not stop.wait(0.04):
                k += 1
                yaw = 0.3 * math.sin(0.05 * k)
                p = PoseStamped()
                p.pose.orientation.z, p.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
                pubs["pose"].publish(p)
                g = PoseStamped()
                g.pose.orientation.w = 1.0
                pubs["goal"].publish(g)
                pubs["score"].publish(GameScore(scene="discrete", trial=0, region=2, error=-yaw, fit_count=k // 3,
                                                elapsed=k * 0.04))
                pubs["fs"].publish(FeedbackState(error=-yaw, workload=0.5, theta_s=0.028, theta_n=0.056))
                pubs["fc"].publish(FeedbackCommand(torque=0.01 * math.sin(0.1 * k)))

        traffic = threading.Thread(target=graph_traffic, daemon=True)
        traffic.start()
        deadline = time.monotonic() + 30.0
        while sub.get_publisher_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        pid = proc.popen.pid

        def cpu(window: float) -> float:
            c0, t0 = cpu_seconds(pid), time.monotonic()
            time.sleep(window)
            return 100.0 * (cpu_seconds(pid) - c0) / (time.monotonic() - t0)

        cpu_idle = cpu(args.cpu_window)
        page = StationClient(url)
        page.connect(30.0)
        page.send({"type": "claim"})
        page.wait_for(lambda m: m.get("type") == "control" and m["granted"], 10.0, "control", since=0)
        # warm-up input (discovery of the station's EF_t writer by this subscription)
        for _ in range(200):
            page.send({"type": "input", "yaw": 1.0})
            with got:
                if got.wait_for(lambda: 1.0 in received, 0.2):
                    break
        cpu_one = cpu(args.cpu_window)
        sent: dict[float, float] = {}
        period = 1.0 / args.rate
        t_next = time.monotonic()
        for i in range(args.inputs):
            yaw = round(-1.0 + 2.0 * (i + 1) / (args.inputs + 2), 6)
            t_next += period
            time.sleep(max(0.0, t_next - time.monotonic()))
            sent[yaw] = time.monotonic()
            page.send_nowait({"type": "input", "yaw": yaw})
        with got:
            got.wait_for(lambda: all(y in received for y in sent), 10.0)
        lat = np.asarray([received[y] - t for y, t in sent.items() if y in received]) * 1e3
        lost = sum(1 for y in sent if y not in received)
        more = [StationClient(url) for _ in range(2)]
        for c in more:
            c.connect(30.0)
        cpu_three = cpu(args.cpu_window)
        states = page.received
        for c in [page, *more]:
            c.close()
        stop.set()
        traffic.join(2.0)
        client.close()
    load = os.getloadavg()
    print(f"operator station benchmark ({os.cpu_count()} CPU cores, load average {load[0]:.1f} {load[1]:.1f} "
          f"{load[2]:.1f}; station at {url}, display {args.display_rate:g} Hz)")
    print(f"page input -> EF_t on /bihap/end_effect_target (localhost WebSocket -> station -> DDS -> this process), "
          f"{lat.size} inputs at {args.rate:g} Hz, {lost} lost:")
    print(f"  p50 {np.percentile(lat, 50):.2f} ms  p90 {np.percentile(lat, 90):.2f} ms  "
          f"p99 {np.percentile(lat, 99):.2f} ms  max {lat.max():.2f} ms  (target p99 <= 20 ms: "
          f"{'met' if np.percentile(lat, 99) <= 20.0 else 'NOT met'})")
    print(f"station CPU (% of one core; graph topics at 25 Hz): no page {cpu_idle:.1f} %, one page {cpu_one:.1f} %, "
          f"three pages {cpu_three:.1f} %  ({states} messages to the first page)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
