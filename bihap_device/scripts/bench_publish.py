#!/usr/bin/env python3
"""What one rclpy publish of ready CDR bytes costs, with and without a matched subscriber.

    ./bihap python bihap_device/scripts/bench_publish.py [--n 5000] [--rate 1000] [--json out.json]

The bridge publishes every device sample it forwards (EF_t and Imu at the IMU's 200 Hz, the
torque sensor at 500 Hz, DeviceState) from bytes it re-packs in place
(:mod:`bihap_common.serialized_stamped`), so what remains per sample is ``Publisher.publish``
itself: with nobody subscribed the rmw drops the sample early; with a subscriber in another
process (what a recorder or ``--subscribe-all`` in ``bihap_eval/scripts/bench_loop.py`` adds)
the DDS writer hands it over. This prints this process's CPU time per publish (µs) in both
cases, at ``--rate`` publishes a second (the sleep's wake-up included, as in the bridge's link
thread, which wakes per frame), and their difference: the floor of what forwarding a sample
to a listener costs on this machine. A benchmark, not a test: numbers depend on the machine.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import subprocess
import sys
import time
from pathlib import Path

import rclpy
from geometry_msgs.msg import WrenchStamped
from rclpy.serialization import serialize_message

_SUBSCRIBER = """
import rclpy, sys
from geometry_msgs.msg import WrenchStamped
rclpy.init()
node = rclpy.create_node('bench_publish_listener')
node.create_subscription(WrenchStamped, sys.argv[1], lambda _b: None, 10, raw=True)
rclpy.spin(node)
"""


def _cpu_us_per_publish(pub, data: bytes, n: int, period: float) -> float:
    t0 = time.process_time()
    for _ in range(n):
        pub.publish(data)
        time.sleep(period)
    return 1e6 * (time.process_time() - t0) / n


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=5000, help="publishes per case")
    ap.add_argument("--rate", type=float, default=1000.0, help="publishes per second (Hz)")
    ap.add_argument("--json", type=Path, help="write the results here")
    args = ap.parse_args(argv)
    if args.n < 100 or not 1.0 <= args.rate <= 10000.0:
        ap.error("--n must be >= 100 and --rate within [1, 10000] Hz")
    os.environ["ROS_DOMAIN_ID"] = str(random.Random(os.getpid()).randrange(120, 200))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    rclpy.init()
    node = rclpy.create_node("bench_publish")
    topic = "/bench_publish/wrench"
    pub = node.create_publisher(WrenchStamped, topic, 10)
    data = serialize_message(WrenchStamped())
    period = 1.0 / args.rate
    results: dict = {"n": args.n, "rate_hz": args.rate, "message": "geometry_msgs/WrenchStamped (CDR bytes)",
                     "rmw": rclpy.utilities.get_rmw_implementation_identifier(),
                     "command": " ".join(["bihap_device/scripts/bench_publish.py", *(argv if argv is not None else sys.argv[1:])])}
    listener = None
    try:
        results["no_subscriber_us"] = round(_cpu_us_per_publish(pub, data, args.n, period), 1)
        print(f"[bench_publish] no subscriber: {results['no_subscriber_us']} us CPU per publish", flush=True)
        listener = subprocess.Popen([sys.executable, "-c", _SUBSCRIBER, topic])
        deadline = time.monotonic() + 30.0
        while pub.get_subscription_count() < 1:
            if time.monotonic() > deadline or listener.poll() is not None:
                raise SystemExit("bench_publish: the listener process did not subscribe within 30 s")
            time.sleep(0.05)
        time.sleep(1.0)  # discovery settles both ways
        results["one_subscriber_us"] = round(_cpu_us_per_publish(pub, data, args.n, period), 1)
        results["delivery_us"] = round(results["one_subscriber_us"] - results["no_subscriber_us"], 1)
        print(f"[bench_publish] 1 subscriber (another process): {results['one_subscriber_us']} us CPU per publish "
              f"(+{results['delivery_us']} us)", flush=True)
    finally:
        if listener is not None:
            listener.kill()
            listener.wait()
        node.destroy_node()
        rclpy.try_shutdown()
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
