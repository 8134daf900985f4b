"""``./bihap station [--device none|emulated|serial://PORT|socket://HOST:PORT]``: a person plays the game.

Starts the graph in real time (wall clock), every node its own process found through
the ament index (:mod:`bihap_eval.graph.runner`), on a private ROS domain:

    sim_node (MuJoCo hand, realtime) <-> policy_node;  feedback_node;  game;
    operator_station (http://127.0.0.1:PORT/);
    --device emulated: device_emulator (pty) + device_bridge (the page turns the emulated hand);
    --device serial:///dev/ttyUSB0 | socket://HOST:PORT | /dev/...: device_bridge to the real cube.

prints the URL, and stops everything on Ctrl-C (SIGINT to every node; the trial being
recorded is closed and marked interrupted). Trial bags go to ``--out`` (default
``out/station``); ``./bihap experiment game --from-bags out/station`` analyses them.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from bihap_eval.experiments.cli import default_checkpoint
from bihap_eval.graph.runner import Graph, GraphError, NodeSpec, sigterm_as_interrupt


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """Command-line options."""
    ap = argparse.ArgumentParser(prog="bihap station", description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="none",
                    help="none (the page is the device), emulated, or a link: serial:///dev/ttyUSB0, "
                         "socket://HOST:PORT, /dev/ttyUSB0 (default none)")
    ap.add_argument("--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1)")
    ap.add_argument("--port", type=int, default=8765, help="port (default 8765; 0 = any free one)")
    ap.add_argument("--allow-remote", action="store_true", help="allow a non-loopback --host")
    ap.add_argument("--out", type=Path, default=Path("out/station"), help="trial bags (default out/station)")
    ap.add_argument("--checkpoint", default=None, help="policy checkpoint (default: the shipped policy)")
    ap.add_argument("--subject", default="S01")
    ap.add_argument("--condition", choices=("on", "off"), default="on", help="feedback on/off")
    ap.add_argument("--scene", choices=("discrete", "continuous"), default="discrete")
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--trial-duration", type=float, default=60.0, help="s scored per trial (default 60)")
    ap.add_argument("--warmup", type=float, default=2.0)
    ap.add_argument("--countdown", type=float, default=3.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--operators", choices=("people", "simulated operators"), default="people",
                    help="who plays, as each trial's metadata says (default people)")
    ap.add_argument("--startup-timeout", type=float, default=120.0)
    return ap.parse_args(argv)


def device_link(device: str) -> str | None:
    """The bridge's serial_for_url link for ``--device`` (None: no bridge; 'emulated': the emulator's pty)."""
    if device == "none":
        return None
    if device == "emulated":
        return "emulated"
    if device.startswith("serial://"):
        return device[len("serial://"):]
    return device


def graph_specs(args: argparse.Namespace, work: Path, checkpoint: str) -> list:
    """The station's nodes."""

    link = device_link(args.device)
    pty = work / "device.pty"
    specs = [
        NodeSpec("bihap_sim", "sim_node", params={"mode": "realtime", "seed": args.seed, "initial_yaw": 0.0,
                                                   "reset_on_drop": True}),
        NodeSpec("bihap_policy", "policy_node", params={"checkpoint": checkpoint, "torch_threads": 1}),
        NodeSpec("bihap_feedback", "feedback_node"),
        NodeSpec("bihap_eval", "game", params={"scene": args.scene, "seed": args.seed,
                                               "trial_duration": float(args.trial_duration),
                                               "warmup": float(args.warmup)}),
    ]
    if link == "emulated":
        specs += [NodeSpec("bihap_device", "device_emulator", params={
                      "transport": "pty", "pty_link": str(pty), "clock": "realtime", "seed": args.seed}),
                  NodeSpec("bihap_device", "device_bridge", params={"url": str(pty)})]
    elif link is not None:
        specs.append(NodeSpec("bihap_device", "device_bridge", params={"url": link}))
    specs.append(NodeSpec("bihap_eval", "operator_station", params={
        "host": args.host, "port": int(args.port), "allow_remote": bool(args.allow_remote),
        "hand_topic": "/bihap/operator/hand_yaw" if link == "emulated" else "",
        "device_present": link is not None, "subject": args.subject, "condition": args.condition,
        "scene": args.scene, "trials": int(args.trials), "trial_duration": float(args.trial_duration),
        "warmup": float(args.warmup), "countdown": float(args.countdown), "seed": int(args.seed),
        "study_dir": str(args.out.resolve()), "operators": args.operators}))
    return specs


def main(argv: list[str] | None = None) -> int:
    """Run the station until Ctrl-C; 0 on a clean stop, 1 when a node failed, 2 on bad options."""

    args = parse_args(argv)
    ckpt = args.checkpoint or default_checkpoint()
    if not (ckpt and Path(ckpt).is_file()):
        print(f"bihap station: no policy checkpoint at {ckpt!r} (use --checkpoint PATH)", file=sys.stderr)
        return 2
    if args.trials < 1:
        print("bihap station: --trials must be >= 1", file=sys.stderr)
        return 2
    work = (args.out / "graph").resolve()
    work.mkdir(parents=True, exist_ok=True)
    undo = sigterm_as_interrupt()
    rc = 0
    try:
        with Graph(work) as graph:
            try:
                graph.start_all(graph_specs(args, work, str(Path(ckpt).resolve())))
                station = graph.get("operator_station")
                m = station.wait_for_output(r"serving (http://\S+/)", timeout=args.startup_timeout)
                print(f"\nbihap station: open {m.group(1)} in a browser "
                      f"(device: {args.device}; trial bags in {args.out}; logs in {work / 'logs'}); Ctrl-C stops\n",
                      flush=True)
                graph.wait_until(lambda: False, float("inf"), "the station stopped", poll=0.5)
            except KeyboardInterrupt:
                print("bihap station: stopping every node", file=sys.stderr)
            except GraphError as exc:
                print(f"bihap station: {exc}", file=sys.stderr)
                rc = 1
            finally:
                codes = graph.stop()
            bad = {k: v for k, v in codes.items() if v != 0}
            if bad:
                print(f"bihap station: unclean node exits {bad}", file=sys.stderr)
                rc = rc or 1
    finally:
        undo()
    return rc


if __name__ == "__main__":
    sys.exit(main())
