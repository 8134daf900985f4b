#!/usr/bin/env python3
"""Plot the feedback strategy over a scripted trajectory (README figure).

The script drives :class:`bihap_feedback.strategy.FeedbackStrategy` with default
parameters at 25 Hz through: a goal step that the object reaches with one
overshoot, a second goal step that the object only partly follows before it jams
(stall -> FAILURE), recovery, and a drop reported by the sim. The flywheel is an
ideal device, J domega/dt = -tau, plus the firmware's momentum desaturation modelled
as a leak of the wheel speed toward 0 (time constant ``--desaturation``, 0 = none),
so the panel shows the momentum budget the strategy works within.

    python bihap_feedback/scripts/plot_scripted_trajectory.py [--out PATH] [--csv PATH]
        [--desaturation SECONDS]

Prints a one-line summary per state segment (time, state, peak |torque|).
"""

from __future__ import annotations

import argparse
import math
import os
import sys

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(_HERE))  # the package from the source tree

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from bihap_feedback.strategy import FeedbackParams, FeedbackStrategy, TaskState  # noqa: E402

DT = 0.04       # control step (s)
DURATION = 14.0  # s
DROP = (11.0, 13.0)  # the sim reports the cube dropped in this interval (s)

STATE_COLOURS = {
    TaskState.UNKNOWN: "#bbbbbb",
    TaskState.REACHED: "#ffffff",
    TaskState.NEAR: "#cfe3ff",
    TaskState.FAR: "#c8efc8",
    TaskState.OVERSHOOT: "#ffd9a0",
    TaskState.FAILURE: "#f7a6a6",
}


def goal_yaw(t: float) -> float:
    """Scripted task goal (rad): 0, then 0.6 at 0.5 s, then -0.3 at 5 s."""
    if t < 0.5:
        return 0.0
    if t < 5.0:
        return 0.6
    return -0.3


def object_yaw(t: float) -> float:
    """Scripted cube yaw (rad)."""
    if t < 0.5:
        return 0.0
    if t < 5.0:  # damped approach: one overshoot
        x = t - 0.5
        return 0.6 - 0.6 * math.exp(-x / 0.6) * math.cos(3.0 * x)
    if t < 9.0:  # heads for -0.3 but jams at -0.1
        return -0.1 + 0.7 * math.exp(-(t - 5.0) / 0.35)
    return -0.1 - 0.2 * (1.0 - math.exp(-(t - 9.0) / 0.3))  # freed: reaches -0.3


def simulate(params: FeedbackParams, desaturation: float = 3.0) -> dict[str, np.ndarray]:
    """Run the strategy over the script; returns the time series.

    ``desaturation`` (s): time constant of the device-side speed leak; 0 disables it.
    """
    s = FeedbackStrategy(params)
    omega = 0.0
    rows = []
    for k in range(int(round(DURATION / DT)) + 1):
        t = k * DT
        dropped = DROP[0] <= t < DROP[1]
        o = s.update(t, goal_yaw(t), object_yaw(t), dropped=dropped, flywheel_speed=omega)
        rows.append((t, o.goal_yaw, o.object_yaw, o.error, o.theta_s, o.theta_n, o.torque,
                     o.torque_saturated, omega, int(o.state), o.vibration_amplitude, o.workload))
        omega += -o.torque * DT / params.flywheel_inertia  # ideal device: tau = -J domega/dt
        if desaturation > 0.0:
            omega *= math.exp(-DT / desaturation)  # firmware momentum desaturation (a leak)
    names = ("t", "goal", "object", "error", "theta_s", "theta_n", "torque", "torque_saturated",
             "omega", "state", "vibration", "workload")
    arr = np.array(rows)
    return {n: arr[:, i] for i, n in enumerate(names)}


def _shade_states(ax, t: np.ndarray, state: np.ndarray) -> None:
    start = 0
    for i in range(1, len(t) + 1):
        if i == len(t) or state[i] != state[start]:
            end = t[i] if i < len(t) else t[-1] + DT
            ax.axvspan(t[start], end, color=STATE_COLOURS[TaskState(int(state[start]))],
                       alpha=0.6, lw=0)
            start = i


def plot(d: dict[str, np.ndarray], params: FeedbackParams, out: str, desaturation: float) -> None:
    """Write the figure to ``out`` (PNG)."""
    t = d["t"]
    fig, axes = plt.subplots(5, 1, figsize=(10, 11.5), sharex=True,
                             gridspec_kw={"height_ratios": [1.1, 1.3, 1.3, 1.0, 0.9]})
    ax = axes[0]
    ax.plot(t, d["goal"], "k--", lw=1.4, label="goal yaw")
    ax.plot(t, d["object"], color="C0", lw=1.8, label="object yaw")
    ax.set_ylabel("yaw (rad)")
    ax.legend(loc="upper right", fontsize=9)
    ax.set_title("Error-adaptive feedback over a scripted trajectory (default parameters, 25 Hz)")

    ax = axes[1]
    _shade_states(ax, t, d["state"])
    ax.fill_between(t, -d["theta_n"], d["theta_n"], color="C2", alpha=0.18, step="post",
                    label=r"$\pm\theta_n$ in force")
    ax.fill_between(t, -d["theta_s"], d["theta_s"], color="C2", alpha=0.35, step="post",
                    label=r"$\pm\theta_s$ in force")
    ax.plot(t, d["error"], color="C3", lw=1.6, label="error e = goal - object")
    lo, hi = float(np.min(d["error"])), float(np.max(d["error"]))
    ax.set_ylim(min(lo, -0.1) - 0.05, max(hi, 0.1) + 0.05)
    ax.set_ylabel("error (rad)")
    ax.legend(loc="upper right", fontsize=9)

    ax = axes[2]
    _shade_states(ax, t, d["state"])
    lim = params.torque_limit * 1e3
    ax.axhline(lim, color="grey", ls=":", lw=1)
    ax.axhline(-lim, color="grey", ls=":", lw=1)
    ax.step(t, d["torque_saturated"] * 1e3, where="post", color="C1", ls="--", lw=1.2,
            label="scaled + saturated (before washout / momentum)")
    ax.step(t, d["torque"] * 1e3, where="post", color="C4", lw=1.8, label="torque sent")
    ax.set_ylabel("torque (mN·m)")
    ax.legend(loc="upper right", fontsize=9)

    ax = axes[3]
    wmax = params.flywheel_speed_limit
    ax.axhline(wmax, color="grey", ls=":", lw=1)
    ax.axhline(-wmax, color="grey", ls=":", lw=1, label=r"$\pm\omega_{max}$")
    leak = f", {desaturation:g} s desaturation leak" if desaturation > 0 else ""
    ax.plot(t, d["omega"], color="C5", lw=1.6,
            label=r"flywheel speed (ideal device $\tau=-J\dot\omega$" + leak + ")")
    ax.set_ylabel("rad/s")
    ax.set_ylim(-1.15 * wmax, 1.15 * wmax)
    ax.legend(loc="upper right", fontsize=9)

    ax = axes[4]
    ax.step(t, d["state"], where="post", color="k", lw=1.6)
    ax.set_yticks([int(s) for s in TaskState])
    ax.set_yticklabels([s.name for s in TaskState], fontsize=8)
    ax.set_ylim(-0.5, 5.5)
    ax.set_ylabel("task state")
    ax2 = ax.twinx()
    ax2.fill_between(t, 0, d["vibration"], step="post", color="C3", alpha=0.35,
                     label="vibration amplitude")
    ax2.plot(t, d["workload"], color="C0", lw=1.2, label="workload $\\ell_t$")
    ax2.set_ylim(0, 1.05)
    ax2.set_ylabel("0..1")
    ax2.legend(loc="center right", fontsize=9)
    ax.set_xlabel("time (s)")
    ax.annotate("stall (cube jammed)", (8.1, 5.0), ha="center", va="bottom", fontsize=8,
                xytext=(8.1, 5.15))
    ax.annotate("sim: cube dropped", (12.0, 5.0), ha="center", va="bottom", fontsize=8,
                xytext=(12.0, 5.15))
    for a in axes:
        a.grid(alpha=0.3)
    handles = [plt.Rectangle((0, 0), 1, 1, facecolor=STATE_COLOURS[s], edgecolor="0.5", lw=0.5)
               for s in
               (TaskState.REACHED, TaskState.NEAR, TaskState.FAR, TaskState.OVERSHOOT,
                TaskState.FAILURE)]
    fig.legend(handles, ["REACHED", "NEAR", "FAR", "OVERSHOOT", "FAILURE"], ncol=5,
               loc="lower center", fontsize=9, frameon=False, bbox_to_anchor=(0.5, 0.0))
    fig.tight_layout(rect=(0, 0.025, 1, 1))
    fig.savefig(out, dpi=100)
    plt.close(fig)


def summary(d: dict[str, np.ndarray]) -> list[str]:
    """One line per state segment."""
    lines, start = [], 0
    t, st = d["t"], d["state"]
    for i in range(1, len(t) + 1):
        if i == len(t) or st[i] != st[start]:
            seg = slice(start, i)
            lines.append(f"{t[start]:6.2f}-{t[i - 1]:6.2f} s  {TaskState(int(st[start])).name:9s} "
                         f"peak |tau| {1e3 * np.max(np.abs(d['torque'][seg])):6.2f} mN·m  "
                         f"vibration {np.max(d['vibration'][seg]):.2f}")
            start = i
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(_HERE), "doc",
                                                  "scripted_trajectory.png"))
    ap.add_argument("--csv", default=None, help="also write the time series as CSV")
    ap.add_argument("--desaturation", type=float, default=3.0,
                    help="device-side wheel-speed leak time constant (s); 0 = none")
    args = ap.parse_args(argv)
    params = FeedbackParams()
    d = simulate(params, args.desaturation)
    plot(d, params, args.out, args.desaturation)
    if args.csv:
        np.savetxt(args.csv, np.column_stack(list(d.values())), delimiter=",",
                   header=",".join(d.keys()), comments="")
    print("\n".join(summary(d)))
    print(f"max |omega| {np.max(np.abs(d['omega'])):.1f} rad/s (limit {params.flywheel_speed_limit:g})")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
