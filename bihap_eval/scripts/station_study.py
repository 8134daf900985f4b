#!/usr/bin/env python3
"""A scripted "human-style" study through the operator station, then Table III from its bags.

    ./bihap python bihap_eval/scripts/station_study.py [--out out/station_study] [--trials 2] [--duration 20]

Starts the station's real-time graph (the same nodes as ``./bihap station``:
sim_node, policy_node, feedback_node, game, operator_station; no device: the page is
the operator's device), then plays 2 subjects x 2 conditions x ``--trials`` trials of
the discrete scene through the page's WebSocket protocol with
:func:`bihap_eval.station.client.play_trial` (a person-like script: reaction delay,
visual noise, bounded turn speed; **not people**: the station labels every trial
``simulated operators``), and finally runs ``./bihap experiment game --from-bags`` on
the recorded trials. Without a device, feedback on/off changes only what the page
shows, and the script does not look at it: the two conditions differ by chance only.
"""
from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from bihap_eval.experiments.cli import default_checkpoint
from bihap_eval.experiments.cli import main as experiment
from bihap_eval.graph.runner import Graph
from bihap_eval.station import cli as station_cli
from bihap_eval.station.client import OperatorStyle, StationClient, run_session


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/station_study"))
    ap.add_argument("--trials", type=int, default=2, help="trials per subject and condition")
    ap.add_argument("--duration", type=float, default=20.0, help="scored s per trial")
    ap.add_argument("--scene", choices=("discrete", "continuous"), default="discrete")
    args = ap.parse_args(argv)


    out = args.out.resolve()
    if out.exists():
        shutil.rmtree(out)
    study = out / "bags"
    opts = station_cli.parse_args(["--port", "0", "--out", str(study), "--trials", str(args.trials),
                                   "--trial-duration", str(args.duration), "--countdown", "1",
                                   "--operators", "simulated operators", "--scene", args.scene])
    styles = {"H1": OperatorStyle(reaction=0.25, gain=2.5, noise=0.004),
              "H2": OperatorStyle(reaction=0.35, gain=1.8, noise=0.008)}
    with Graph(out / "graph") as graph:
        graph.start_all(station_cli.graph_specs(opts, out / "graph", default_checkpoint()))
        url = graph.get("operator_station").wait_for_output(r"serving (http://\S+/)", 120.0).group(1)
        page = StationClient(url)
        page.connect(60.0)
        try:
            page.wait_state(lambda s: s["object_yaw"] is not None and s["score"] is not None, 180.0, "no graph")
            for n, (subject, style) in enumerate(styles.items()):
                for condition in ("on", "off"):
                    done = run_session(page, subject=subject, condition=condition, scene=args.scene,
                                       trials=args.trials, style=style, timeout_per_trial=args.duration + 60.0,
                                       seed=n)
                    print(f"{subject} feedback {condition}: " + ", ".join(f"{d['fit_count']}" for d in done),
                          file=sys.stderr, flush=True)
        finally:
            page.close()
        graph.stop()
    return experiment(["game", "--from-bags", str(study), "--out", str(out), "--allow-dirty"])


if __name__ == "__main__":
    sys.exit(main())
