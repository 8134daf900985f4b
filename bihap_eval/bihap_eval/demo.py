"""``./bihap demo [--out DIR] [--duration S]``: the whole Bi-Hap closed loop, recorded and reported.

Graph (every node its own process, found through the ament index like ``ros2 run``,
on a private ROS domain; real time, wall clock)::

    simulated_operator --/bihap/operator/hand_yaw--> device_emulator (pty)
        ==wire protocol==> device_bridge --/bihap/end_effect_target--> policy_node
        --/bihap/hand/command--> sim_node --/bihap/object/pose--> game, feedback_node, operator
    game --/bihap/task/goal--> feedback_node, operator
    feedback_node --/bihap/feedback/command--> device_bridge --> emulator flywheel torque
        --> /bihap/device/torque_sensor --> operator (the torque on the hand)
    recorder: /bihap/**, /clock, /diagnostics -> DIR/bag/ (MCAP rosbag2)

The operator is a **simulated operator** (:mod:`bihap_eval.simulated_operator.model`, subject A by
default): every number in the report comes from it, not from a person. The run lasts
one game trial (``--duration`` s scored, after the game's 2 s warm-up); progress is
printed every 2 s. Ctrl-C stops every node with SIGINT; the recorder finalises the bag,
and the report is still written from what was recorded.

Outputs in DIR (default ``out/demo``): ``bag/``, ``report.md``, ``demo.png``,
``demo.json``, ``logs/`` (each node's output).

When the game or operator nodes are not available, the demo falls back to the
reference generator as the EF_t source (the bridge's EF_t is then remapped away) and
says so in the report.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import math
import shutil
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from bihap_eval import metrics
from bihap_eval.bags.signals import extract_signals, tracking_pairs
from bihap_eval.bags.storage import BagReader, read_bag_decoded
from bihap_eval.experiments.cli import default_checkpoint
from bihap_eval.graph.runner import (
    Graph,
    GraphClient,
    GraphError,
    NodeSpec,
    Progress,
    git_revision,
    sigterm_as_interrupt,
)

SCORE_TOPIC = "/bihap/game/score"


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """Command-line options."""
    ap = argparse.ArgumentParser(prog="bihap demo", description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default out/demo)")
    ap.add_argument("--duration", type=float, default=60.0, help="scored game time (s, default 60)")
    ap.add_argument("--scene", choices=("discrete", "continuous"), default="discrete")
    ap.add_argument("--subject", default="A", help="simulated subject A-E (default A)")
    ap.add_argument("--no-feedback", action="store_true", help="operator feels no torque/vibration")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--checkpoint", default=None, help="policy checkpoint (default: shipped, else dev run)")
    ap.add_argument("--startup-timeout", type=float, default=90.0, help="s to wait for the loop to run")
    return ap.parse_args(argv)


def full_loop_available() -> bool:
    """The game and operator node modules exist."""
    return all(importlib.util.find_spec(m) is not None
               for m in ("bihap_eval.game.game", "bihap_eval.simulated_operator.simulated_operator"))


def graph_specs(args: argparse.Namespace, out: Path, checkpoint: str, full: bool) -> list:
    """The demo's nodes (recorder first: it stops last)."""

    link = out / "device.pty"
    specs = [
        NodeSpec("bihap_eval", "recorder", params={"output": str(out / "bag"), "poll_period": 0.1}),
        NodeSpec("bihap_device", "device_emulator",
                 params={"transport": "pty", "pty_link": str(link), "clock": "realtime", "seed": args.seed}),
        NodeSpec("bihap_device", "device_bridge", params={"url": str(link)},
                 remaps={} if full else {"/bihap/end_effect_target": "/bihap/device/end_effect_target"}),
        NodeSpec("bihap_sim", "sim_node", params={"mode": "realtime", "seed": args.seed, "initial_yaw": 0.0,
                                                         "reset_on_drop": True}),
        NodeSpec("bihap_policy", "policy_node", params={"checkpoint": checkpoint, "torch_threads": 1}),
        NodeSpec("bihap_feedback", "feedback_node"),
    ]
    if full:
        specs += [
            NodeSpec("bihap_eval", "game", params={
                "scene": args.scene, "seed": args.seed, "trial_duration": float(args.duration)}),
            NodeSpec("bihap_eval", "simulated_operator", params={
                "subject": args.subject, "seed": args.seed, "feedback_enabled": not args.no_feedback,
                "clock": "realtime"}),
        ]
    else:
        specs.append(NodeSpec("bihap_eval", "reference_generator",
                              params={"waveform": "sine", "amplitude": 0.25, "omega": 0.1}))
    return specs


class _Watch:
    """The demo's own subscriptions: the game score and the feedback torque."""

    def __init__(self, client: GraphClient) -> None:
        from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: PLC0415 - lazy: rclpy-free at import time

        from bihap_msgs.msg import DeviceState, FeedbackCommand, GameScore, HandCommand  # noqa: PLC0415 - lazy: rclpy-free at import time

        self.lock = threading.Lock()
        self.score: Any = None
        self.finished = threading.Event()
        self.torque = 0.0
        self.n_cmd = 0
        self.n_hand = 0
        self.n_device = 0
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        client.node.create_subscription(GameScore, SCORE_TOPIC, self._on_score, qos)
        client.node.create_subscription(FeedbackCommand, "/bihap/feedback/command", self._on_cmd, 10)
        client.node.create_subscription(HandCommand, "/bihap/hand/command", self._on_hand, 10)
        client.node.create_subscription(DeviceState, "/bihap/device/state", self._on_device, 10)

    def _on_hand(self, _msg: Any) -> None:
        self.n_hand += 1

    def _on_device(self, _msg: Any) -> None:
        self.n_device += 1

    def _on_score(self, msg: Any) -> None:
        with self.lock:
            self.score = msg
        if msg.finished:
            self.finished.set()

    def _on_cmd(self, msg: Any) -> None:
        with self.lock:
            self.torque = float(msg.torque)
            self.n_cmd += 1


def run_demo(args: argparse.Namespace) -> dict:
    """Start the graph, run one game trial, stop everything; what happened (for the report)."""

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    bag = out / "bag"
    if bag.exists():
        shutil.rmtree(bag)
    ckpt = args.checkpoint or default_checkpoint()
    full = full_loop_available()
    info: dict[str, Any] = {"full_loop": full, "checkpoint": ckpt, "bag": str(bag), "interrupted": False,
                            "duration": args.duration, "scene": args.scene, "subject": args.subject,
                            "feedback": not args.no_feedback, "seed": args.seed}
    t0 = time.monotonic()
    with Graph(out) as graph:
        info["domain_id"] = graph.domain_id
        try:
            graph.start_all(graph_specs(args, out.resolve(), ckpt, full))
            client = GraphClient("bihap_demo")
            try:
                watch = _Watch(client)
                total = args.duration + 2.0
                prog = Progress("demo", total, unit="s game time", period=2.0)

                def running() -> bool:
                    # every part is up: the policy answers, the device talks, feedback flows
                    return (watch.n_hand > 0 and watch.n_device > 0 and watch.n_cmd > 0
                            and (watch.score is not None or not full))

                graph.wait_until(running, args.startup_timeout,
                                 "the closed loop did not start (no policy command, device state, "
                                 "feedback command or game score)")
                info["startup_s"] = round(time.monotonic() - t0, 1)
                t_run = time.monotonic()

                def tick() -> None:
                    with watch.lock:
                        s, tau = watch.score, watch.torque
                    if s is not None:
                        done = float(s.elapsed) + 2.0
                        extra = (f"fit {s.fit_count:4d}  targets {s.targets_completed:2d}  "
                                 f"error {s.error:+.3f} rad  torque {tau * 1e3:+6.2f} mN·m")
                    else:
                        done, extra = time.monotonic() - t_run, f"torque {tau * 1e3:+6.2f} mN·m"
                    prog.update(max(done, 0.0), extra)

                limit = total + 30.0
                graph.wait_until(lambda: watch.finished.is_set() or
                                 (not full and time.monotonic() - t_run >= total),
                                 limit, "the game did not finish", progress=tick, poll=0.2)
                tick()
                with watch.lock:
                    s = watch.score
                if s is not None:
                    info["final_score"] = {"fit_count": int(s.fit_count),
                                           "targets_completed": int(s.targets_completed),
                                           "elapsed": float(s.elapsed), "finished": bool(s.finished)}
            finally:
                client.close()
        except KeyboardInterrupt:
            info["interrupted"] = True
            print("bihap demo: interrupted; stopping every node (the bag is finalised)", file=sys.stderr)
        finally:
            info["exit_codes"] = graph.stop()
    info["wall_s"] = round(time.monotonic() - t0, 1)
    return info


# ------------------------------------------------------------------ report (from the bag)
def demo_bag_metrics(bag: Path) -> dict:
    """Numbers of the run, computed from the bag."""

    res: dict[str, Any] = {}
    reader = BagReader(bag)
    res["topics"] = {k: v.count for k, v in sorted(reader.topics().items())}
    sig = extract_signals(bag)
    pairs = tracking_pairs(sig, time_base="header")
    res["truncated"] = sig.truncated
    if "yaw" in pairs:
        p = pairs["yaw"]
        e = p.error
        res["yaw"] = {"goal_topic": p.desired_topic, "samples": int(e.size),
                      "rmse": metrics.rmse(p.measured, p.desired),
                      "fit_count_from_bag": metrics.fit_count(e),
                      "mean_abs_error": float(np.mean(np.abs(e)))}
        res["_yaw"] = p
    if "torque" in pairs:
        p = pairs["torque"]
        res["torque"] = {"samples": int(p.t.size), "rmse": metrics.rmse(p.measured, p.desired),
                         "command_mean_abs": float(np.mean(np.abs(p.desired))),
                         "command_max_abs": float(np.max(np.abs(p.desired))),
                         "measured_mean_abs": float(np.mean(np.abs(p.measured))),
                         "active_share": float(np.mean(np.abs(p.desired) > 1e-9))}
        res["_torque"] = p
    if "target_yaw" in sig.series:
        s = sig.series["target_yaw"]
        res["_ef"] = s
    scores = [m.msg for m in read_bag_decoded(bag, [SCORE_TOPIC])] if SCORE_TOPIC in res["topics"] else []
    if scores:
        last = scores[-1]
        res["game"] = {"fit_count": int(last.fit_count), "targets_completed": int(last.targets_completed),
                       "finished": bool(last.finished), "scene": last.scene, "elapsed": float(last.elapsed)}
    return res


def write_plot(res: dict, path: Path) -> str:
    """demo.png: goal / EF_t / cube yaw, and torque command vs measured."""
    import matplotlib  # noqa: PLC0415 - lazy: matplotlib is slow to import

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 - lazy: matplotlib is slow to import

    fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), dpi=100, sharex=True)
    t_ref = None
    if "_yaw" in res:
        p = res["_yaw"]
        t_ref = float(p.t[0])
        axes[0].plot(p.t - t_ref, p.desired, lw=1.2, label="game goal")
        axes[0].plot(p.t - t_ref, p.measured, lw=1.0, label="cube yaw (sim)")
    if "_ef" in res and t_ref is not None:
        s = res["_ef"]
        t = s.times("header") if s.header_usable() else s.times("receive")
        v = s.value + 2 * math.pi * round(float(np.mean(res["_yaw"].measured) - np.mean(s.value)) / (2 * math.pi))
        axes[0].plot(t - t_ref, v, lw=0.8, alpha=0.7, label="EF_t (device yaw)")
    axes[0].set_ylabel("yaw (rad)")
    axes[0].legend(fontsize=8, loc="upper right")
    if "_torque" in res:
        p = res["_torque"]
        t0 = t_ref if t_ref is not None else float(p.t[0])
        axes[1].plot(p.t - t0, p.measured * 1e3, lw=0.6, alpha=0.8, label="measured (torque sensor)")
        axes[1].plot(p.t - t0, p.desired * 1e3, lw=1.0, label="feedback command")
        axes[1].legend(fontsize=8, loc="upper right")
    axes[1].set_ylabel("torque (mN·m)")
    axes[1].set_xlabel("t (s)")
    fig.suptitle("Bi-Hap demo (simulated operator)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path.name


def write_report(info: dict, out: Path) -> Path:
    """report.md (and demo.json) from the run info and the bag."""

    bag = Path(info["bag"])
    lines = ["# Bi-Hap demo report", "",
             f"Date: {time.strftime('%Y-%m-%d %H:%M:%S')}; git revision {git_revision()}; "
             f"ROS_DOMAIN_ID {info.get('domain_id')}; command `./bihap demo "
             f"{' '.join(info.get('argv', []))}`.", ""]
    if info["full_loop"]:
        lines += ["The whole closed loop ran in real time: a **simulated operator** (subject "
                  f"{info['subject']}, feedback {'on' if info['feedback'] else 'off'}) holds the emulated "
                  "device; device bridge, policy, MuJoCo hand, feedback controller and the game "
                  f"({info['scene']} scene, {info['duration']:g} s trial). Every number below comes from a "
                  "simulated operator, not a person.", ""]
    else:
        lines += ["The game/operator nodes are not available: the end-effect target came from the reference "
                  "generator (sine A = 0.25 rad, ω = 0.1 rad/step) instead of the device; device bridge, "
                  "policy, sim and feedback ran.", ""]
    if info.get("interrupted"):
        lines += ["**Interrupted with Ctrl-C**: the numbers cover the part that ran.", ""]
    lines += ["## Nodes", "", "| node | exit code | log |", "|---|---|---|"]
    lines += [f"| {k} | {v} | logs/{k}.log |" for k, v in info.get("exit_codes", {}).items()]
    lines += ["", f"Start-up {info.get('startup_s', '–')} s; whole run {info.get('wall_s', '–')} s; "
              f"checkpoint `{info['checkpoint']}`.", ""]
    plot = None
    res: dict[str, Any] = {}
    if bag.exists():
        try:
            res = demo_bag_metrics(bag)
        except Exception as exc:  # noqa: BLE001 - the report says what failed
            lines += [f"Bag analysis failed: {exc}", ""]
    else:
        lines += ["No bag was written.", ""]
    if res:
        lines += ["## Results (computed from the bag)", ""]
        g = res.get("game")
        if g:
            lines.append(f"- game: fit count **{g['fit_count']}**, targets completed {g['targets_completed']}, "
                         f"scene {g['scene']}, finished {g['finished']} (last /bihap/game/score)")
        y = res.get("yaw")
        if y:
            lines.append(f"- yaw error (goal {y['goal_topic']} vs cube): RMSE {y['rmse']:.4f} rad, mean |e| "
                         f"{y['mean_abs_error']:.4f} rad over {y['samples']} poses; steps within ±1.6°: "
                         f"{y['fit_count_from_bag']}")
        tq = res.get("torque")
        if tq:
            lines.append(f"- torque: command mean |τ| {tq['command_mean_abs'] * 1e3:.2f} mN·m (max "
                         f"{tq['command_max_abs'] * 1e3:.2f}), active {100 * tq['active_share']:.0f} % of samples; "
                         f"measured mean |τ| {tq['measured_mean_abs'] * 1e3:.2f} mN·m; RMSE measured vs "
                         f"command {tq['rmse'] * 1e3:.2f} mN·m over {tq['samples']} sensor samples")
        lines += [f"- bag `{bag}`{' (truncated)' if res.get('truncated') else ''}: "
                  + ", ".join(f"{k} {v}" for k, v in res["topics"].items()), ""]
        try:
            plot = write_plot(res, out / "demo.png")
            lines += [f"![demo]({plot})", ""]
        except Exception as exc:  # noqa: BLE001
            lines += [f"(no plot: {exc})", ""]
    report = out / "report.md"
    report.write_text("\n".join(lines))
    public = {k: v for k, v in res.items() if not k.startswith("_")}
    (out / "demo.json").write_text(json.dumps({"run": info, "results": public}, indent=1, default=str))
    return report


def main(argv: list[str] | None = None) -> int:
    """Run the demo; 0 when every node ran and stopped cleanly and the report was written."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(argv)
    if not (args.duration > 0 and math.isfinite(args.duration)):
        print("bihap demo: --duration must be a positive number of seconds", file=sys.stderr)
        return 2

    undo = sigterm_as_interrupt()
    try:
        info = run_demo(args)
    except GraphError as exc:
        print(f"bihap demo: {exc}", file=sys.stderr)
        return 1
    finally:
        undo()
    info["argv"] = argv
    report = write_report(info, args.out)
    print(report.read_text())
    print(f"bihap demo: report {report}; bag {info['bag']}", file=sys.stderr)
    bad = {k: v for k, v in info.get("exit_codes", {}).items() if v != 0}
    if bad:
        print(f"bihap demo: unclean node exits {bad}", file=sys.stderr)
        return 1
    if info.get("interrupted"):
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
