"""``./bihap report [DIR]``: DIR/report.md from the experiments' JSON results, with PNG plots.

Reads ``DIR/policy_tracking.json``, ``DIR/device_torque.json`` and ``DIR/game.json``
(whichever exist; written by ``./bihap experiment NAME --out DIR``) and writes:

- each table beside the paper's numbers with the ratio ours / paper;
- ``tracking_sine.png`` / ``tracking_square.png`` (goal vs object yaw, like the paper's
  Fig. 6-7), ``torque.png`` (reference vs measured torque, Fig. 8), ``game.png``;
- ``hand.png``: a rendered frame of the simulated hand (MuJoCo offscreen,
  ``MUJOCO_GL=osmesa`` unless set); one line saying so when no GL backend works;
- how every number was produced: command, bag, seed, git revision, checkpoint, and
  whether it ran over the ROS graph. Game numbers are marked as coming from
  simulated operators.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from bihap_eval.experiments import device_torque, policy_tracking
from bihap_eval.experiments.game import experiment as game_experiment
from bihap_eval.graph.runner import git_revision
from bihap_eval.workspace import workspace_root

DEFAULT_DIR = Path("out/experiments")
FILES = {"policy-tracking": "policy_tracking.json", "device-torque": "device_torque.json",
         "game": "game.json"}


def _plt() -> Any:
    import matplotlib  # noqa: PLC0415 - lazy: matplotlib is slow to import

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 - lazy: matplotlib is slow to import

    return plt


def plot_tracking(result: dict, out: Path) -> list[str]:
    """Goal vs object yaw of the first test of each row; one PNG per waveform."""
    plt = _plt()
    names = []
    for wave in ("sine", "square"):
        rows = [r for r in result["rows"] if r["waveform"] == wave and r.get("plot")]
        if not rows:
            continue
        fig, axes = plt.subplots(len(rows), 1, figsize=(8, 2.3 * len(rows)), dpi=100, squeeze=False)
        for ax, r in zip(axes[:, 0], rows):
            p = r["plot"]
            ax.plot(p["t"], p["goal"], lw=1.2, label="goal yaw (EF_t)")
            ax.plot(p["t"], p["yaw"], lw=1.0, label="object yaw")
            ax.set_title(f"{wave} A={r['amplitude']:g} rad, ω={r['omega']:g} rad/step", fontsize=9)
            ax.set_ylabel("yaw (rad)")
        axes[-1, 0].set_xlabel("t (s) = step × 0.04 s")
        axes[0, 0].legend(fontsize=8, loc="upper right")
        fig.tight_layout()
        name = f"tracking_{wave}.png"
        fig.savefig(out / name)
        plt.close(fig)
        names.append(name)
    return names


def plot_torque(result: dict, out: Path) -> str | None:
    """Reference vs measured torque traces."""
    plots = result.get("plots") or {}
    if not plots:
        return None
    plt = _plt()
    fig, axes = plt.subplots(len(plots), 1, figsize=(8, 2.6 * len(plots)), dpi=100, squeeze=False)
    for ax, (title, p) in zip(axes[:, 0], plots.items()):
        ax.plot(p["t"], [x * 1e3 for x in p["measured"]], lw=0.6, alpha=0.8, label="measured (500 Hz sensor)")
        ax.plot(p["t"], [x * 1e3 for x in p["desired"]], lw=1.2, label="reference")
        ax.set_title(title + " (emulated device, velocity PID)", fontsize=9)
        ax.set_ylabel("torque (mN·m)")
    axes[-1, 0].set_xlabel("t (s)")
    axes[0, 0].legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(out / "torque.png")
    plt.close(fig)
    return "torque.png"


def plot_game(result: dict, out: Path) -> str | None:
    """Goal, cube and hand yaw of one trial (simulated operator)."""
    p = result.get("plot")
    if not p or "t" not in p:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 3), dpi=100)
    for k, label in (("goal", "game goal"), ("object_yaw", "cube yaw"), ("hand_yaw", "operator hand yaw")):
        if k in p:
            ax.plot(p["t"], p[k], lw=1.0, label=label)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("yaw (rad)")
    ax.set_title(f"game, {p.get('scene')} scene, simulated subject {p.get('subject')} (feedback on)", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "game.png")
    plt.close(fig)
    return "game.png"


def render_hand(out: Path) -> str:
    """hand.png via HandSim(render_mode='rgb_array'); a one-line reason when it fails."""
    os.environ.setdefault("MUJOCO_GL", "osmesa")
    try:
        from bihap_sim.hand_sim import HandSim  # noqa: PLC0415 - lazy: MuJoCo loads a native library

        sim = HandSim(render_mode="rgb_array")
        try:
            sim.reset(seed=0, initial_yaw=0.3, goal_yaw=0.0)
            frame = sim.render()
        finally:
            sim.close()
        plt = _plt()
        plt.imsave(out / "hand.png", frame)
        return "![hand](hand.png)"
    except Exception as exc:  # noqa: BLE001 - no GL backend: say so
        return f"(no rendered frame: no working GL backend for MuJoCo, MUJOCO_GL={os.environ.get('MUJOCO_GL')}: " \
               f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"


def provenance_lines(result: dict) -> list[str]:
    """How a result was produced."""
    pv = result.get("provenance", {})
    lines = [f"- command: `{pv.get('command', '?')}` ({pv.get('date', '?')}, git {pv.get('git_revision', '?')}, "
             f"{result.get('wall_s', '?')} s)",
             f"- over the ROS graph: **{result.get('over_ros_graph')}**"
             + (f" — {result['how']}" if result.get("how") else ""),
             f"- seed: {result.get('seed')}; quick: {result.get('quick')}"]
    if result.get("bag"):
        lines.append(f"- bag: `{result['bag']}`; metrics: {result.get('metrics_source', '')}")
    if pv.get("checkpoint"):
        lines.append(f"- checkpoint: `{pv['checkpoint']}`")
    machine = pv.get("machine") or {}
    if machine.get("before") and machine.get("after"):
        lines.append(f"- machine speed (`bihap_eval.experiments.machine`: the simulation core alone, no ROS): "
                     f"{machine['before']['core_steps_per_s']} steps/s before the run, "
                     f"{machine['after']['core_steps_per_s']} after")
    return lines


def build_report(d: Path) -> Path:
    """Write ``d/report.md``; returns its path."""

    results = {}
    for name, fname in FILES.items():
        f = d / fname
        if f.is_file():
            results[name] = json.loads(f.read_text())
    lines = ["# Bi-Hap experiments: our numbers beside the paper's", "",
             f"Written {time.strftime('%Y-%m-%d %H:%M:%S')} by `./bihap report {d}` at git {git_revision()}. "
             "Ratio = ours / paper (lower is better except fit count).", ""]
    if not results:
        lines.append(f"No experiment results in {d} (run `./bihap experiment NAME --out {d}`).")
    lines += ["## The simulated hand", "", render_hand(d), ""]
    if "policy-tracking" in results:
        r = results["policy-tracking"]
        lines += ["## Policy tracking (Tables I and II)", "",
                  f"Time base: {r.get('time_base')}. {r.get('tests_per_row')} tests per row, "
                  f"{r.get('steps_per_test')} steps each; lockstep ROS graph "
                  f"({r.get('steps_per_s')} steps/s).", ""]
        lines += policy_tracking.table_lines(r)
        for name in plot_tracking(r, d):
            lines += [f"![{name}]({name})", ""]
        lines += provenance_lines(r) + [""]
    if "device-torque" in results:
        r = results["device-torque"]
        dev = r.get("device") or {}
        lines += ["## Device torque on the emulated device (Tables IV and V)", ""]
        if str(dev.get("plant", "")).startswith("paper"):
            lines += ["**These numbers come from the emulated device calibrated to the paper's hardware "
                      "(bihap_device.calibration: motor, torque slew of the paper's mode, Wi-Fi delay and sensor "
                      "noise fitted so that the paper's gains reproduce its velocity-PID rows; record: "
                      f"{dev.get('calibration_record')}), not from the paper's hardware.** The calibration "
                      "reproduces Table V (overshoot, rise time, RMSE within 4–28 %) but not Table IV (2 of "
                      "its 8 values within ±30 %; bihap_device/README.md says why), so the velocity_pid rows "
                      "are the paper's device only for squares. "
                      + (r["wheel_start"][:1].upper() + r["wheel_start"][1:] + "." if r.get("wheel_start") else ""),
                      ""]
        else:
            lines += ["**These numbers come from the emulated device (bihap_device.emulator: assumed motor and "
                      "flywheel parameters, see bihap_device/README.md), not from the paper's hardware.**", ""]
        lines += device_torque.table_lines(r)
        name = plot_torque(r, d)
        if name:
            lines += [f"![torque]({name})", ""]
        lines += provenance_lines(r) + [""]
    if "game" in results:
        r = results["game"]
        # who played (simulated operators or people) is said once, by the table's own note
        lines += ["## Telemanipulation game (Table III)", ""]
        lines += game_experiment.table_lines(r)
        name = plot_game(r, d)
        if name:
            lines += [f"![game]({name})", ""]
        lines += provenance_lines(r) + [""]
    path = d / "report.md"
    # paths inside the repository relative to it: the report reads the same on every machine
    path.write_text("\n".join(lines).replace(str(workspace_root()).rstrip("/") + "/", ""))
    return path


def main(argv: list[str] | None = None) -> int:
    """``./bihap report [DIR]``."""
    ap = argparse.ArgumentParser(prog="bihap report", description=__doc__.splitlines()[0])
    ap.add_argument("dir", nargs="?", type=Path, default=DEFAULT_DIR,
                    help=f"folder with the experiments' JSON (default {DEFAULT_DIR})")
    args = ap.parse_args(argv)
    if not args.dir.is_dir():
        print(f"bihap report: no folder {args.dir}", file=sys.stderr)
        return 2
    path = build_report(args.dir)
    print(f"bihap report: wrote {path}")
    return 0


__all__ = ["build_report", "main", "render_hand"]
