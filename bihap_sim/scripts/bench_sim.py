"""Benchmark: core steps/s vs lockstep steps/s over topics with a trivial commander.

Run: ``./bihap python bihap_sim/scripts/bench_sim.py [--steps N]``. Starts ``sim_node`` in
lockstep as a real process (through the ament index, like ``ros2 run``), answers every
observation with a zero command from this process, and prints both rates as JSON.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import threading
import time

from bihap_sim.hand_sim import core_rate


def topic_rate(steps: int) -> dict:
    import rclpy  # noqa: PLC0415 - lazy: rclpy-free at import time
    import rclpy.executors  # noqa: PLC0415 - lazy: rclpy-free at import time
    from ament_index_python.packages import get_package_prefix  # noqa: PLC0415 - lazy: rclpy-free at import time
    from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: PLC0415 - lazy: rclpy-free at import time

    from bihap_msgs.msg import HandCommand, HandObservation  # noqa: PLC0415 - lazy: rclpy-free at import time

    os.environ.setdefault("ROS_DOMAIN_ID", str(50 + os.getpid() % 40))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    exe = os.path.join(get_package_prefix("bihap_sim"), "lib", "bihap_sim", "sim_node")
    proc = subprocess.Popen([exe, "--ros-args", "-p", "mode:=lockstep", "-p", f"max_steps:={steps}",
                             "-p", "seed:=1", "--log-level", "error"])
    rclpy.init()
    node = rclpy.create_node("bench_commander")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(HandCommand, "/bihap/hand/command", qos)
    done = threading.Event()
    times: list[float] = []
    zeros = [0.0] * 20

    def on_obs(msg: HandObservation) -> None:
        times.append(time.perf_counter())
        cmd = HandCommand()
        cmd.step = msg.step
        cmd.action = zeros
        pub.publish(cmd)
        if len(times) > steps:
            done.set()

    node.create_subscription(HandObservation, "/bihap/hand/observation", on_obs, qos)
    ex = rclpy.executors.SingleThreadedExecutor()  # EventsExecutor.spin() hangs in rclpy 7.1.6
    ex.add_node(node)
    th = threading.Thread(target=ex.spin, daemon=True)
    th.start()
    done.wait(timeout=300)
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=20)
    ex.shutdown()
    th.join(timeout=10.0)  # spin returns after shutdown: a daemon thread left in rclpy at exit aborts
    node.destroy_node()    # the interpreter ("terminate called without an active exception")
    rclpy.shutdown()
    n = len(times) - 1
    return {"lockstep_steps_per_s": n / (times[-1] - times[0]) if n > 0 else 0.0, "steps": n}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--steps", type=int, default=2000)
    args = p.parse_args()
    core = core_rate(args.steps)
    topics = topic_rate(args.steps)
    print(json.dumps({"core_steps_per_s": round(core, 1), **{k: round(v, 1) if isinstance(v, float) else v
                                                            for k, v in topics.items()},
                      "ratio": round(topics["lockstep_steps_per_s"] / core, 3)}))


if __name__ == "__main__":
    main()
