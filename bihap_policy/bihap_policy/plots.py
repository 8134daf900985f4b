"""Learning-curve plot: success vs env steps and vs wall time, from a run's metrics.csv."""
from __future__ import annotations

import csv
import hashlib
import json
from pathlib import Path

import numpy as np

from bihap_policy.checkpoint import read_config_changes

#: The repository root of a source checkout (run paths in configs are relative to it).
_REPO_ROOT = Path(__file__).resolve().parents[2]

BAR_01 = 0.90
"""Shipping bar: success at the last step with the 0.1 rad threshold."""
BAR_005 = 0.80
"""Shipping bar with the paper's 0.05 rad threshold."""


def rolling_mean(values: list[float], window: int) -> np.ndarray:
    """Trailing mean over up to ``window`` values (shorter at the start)."""
    a = np.asarray(values, dtype=float)
    c = np.cumsum(np.r_[0.0, a])
    idx = np.arange(1, a.size + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def plot_learning_curve(csv_path: Path, png_path: Path, title: str | None = None, window: int = 5) -> None:
    """Write a two-panel PNG: success at 0.1 / 0.05 rad vs env steps and vs wall-clock hours.

    Thin lines are the periodic evaluations (few episodes each, noisy), thick lines their
    trailing mean over ``window`` evaluations; dotted horizontals are the shipping bar; grey
    verticals mark resume-time config changes from ``overrides.log``.
    """
    import matplotlib  # noqa: PLC0415 - lazy: matplotlib is slow to import

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 - lazy: matplotlib is slow to import

    rows = list(csv.DictReader(Path(csv_path).open()))
    if not rows:
        return
    steps = [float(r["env_steps"]) / 1e6 for r in rows]
    hours = [float(r["wall_time_s"]) / 3600 for r in rows]
    changes = read_config_changes(Path(csv_path).parent)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    for ax, x, label, ckey, scale in [(axes[0], steps, "env steps (millions)", "env_steps", 1e6),
                                      (axes[1], hours, "wall time (h, 2-core CPU)", "wall_time_s", 3600)]:
        for key, colour in [("success_rate_0.1", "C0"), ("success_rate_0.05", "C1")]:
            y = [float(r[key]) for r in rows]
            ax.plot(x, y, "-", color=colour, alpha=0.3, lw=0.8)
            ax.plot(x, rolling_mean(y, window), "-", color=colour, lw=2,
                    label=f"{key.replace('_', ' ')} (mean of {window})")
        ax.plot(x, [float(r["train_success"]) for r in rows], ":", color="C2", label="train success")
        ax.axhline(BAR_01, color="C0", ls=":", lw=1)
        ax.axhline(BAR_005, color="C1", ls=":", lw=1)
        for ch in changes:
            ax.axvline(float(ch[ckey]) / scale, color="0.5", lw=1)
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
        ax.set_ylim(-0.02, 1.02)
    for ch in changes:
        axes[0].annotate(", ".join(ch["overrides"]) + " ", (float(ch["env_steps"]) / 1e6, 0.98),
                         fontsize=6, va="top", ha="right", color="0.3")
    axes[0].set_ylabel("success at the last step")
    axes[0].legend(loc="lower right", fontsize=7)
    fig.suptitle(title or f"DDPG+HER on BiHap/RotateZ-v0 ({Path(csv_path).parent.name}); dotted: the bar")
    fig.tight_layout()
    fig.savefig(png_path, dpi=110)
    plt.close(fig)


def warm_start_offset(run_dir: Path) -> tuple[int, float]:
    """(env steps, wall time in s) a warm-started run's own counters start after: its source's,
    in all (:func:`source_in_all`: a source that was itself warm-started adds its own source's).

    From ``config.json`` ``extra.init_from`` (``train.describe_init_source``), only when the source
    trained on the run's own task (``source_env_id`` equal to the run's ``env_id``: a warm start
    from another task is a new curve). (0, 0.0) for a run from scratch.
    """
    cfg_path = Path(run_dir) / "config.json"
    cfg = json.loads(cfg_path.read_text()) if cfg_path.exists() else {}
    init = cfg.get("extra", {}).get("init_from")
    if not init or init.get("source_env_id", cfg.get("env_id")) != cfg.get("env_id"):
        return 0, 0.0
    return source_in_all(init)


def source_in_all(init: dict, _depth: int = 0) -> tuple[int, float]:
    """(env steps, wall time in s) of a warm start's source checkpoint in all: its own counters
    (``init`` is a ``train.describe_init_source`` record) plus, when the source was warm-started
    too, its source's (``init['source_offset']``, recorded since session 23; for older records
    read from the source file's own config when it is there with the recorded sha256, else 0).
    Runs recorded before session 19 have no ``wall_time_s``: it is read from that file too.
    """
    steps, wall = int(init.get("env_steps", 0)), init.get("wall_time_s")
    offset = init.get("source_offset")
    if offset is None or wall is None:
        source = _read_source(init)
        if wall is None:
            wall = (source or {}).get("counters", {}).get("wall_time_s")
        if offset is None:
            parent = ((source or {}).get("config") or {}).get("extra", {}).get("init_from")
            offset = dict(zip(("env_steps", "wall_time_s"), source_in_all(parent, _depth + 1))) \
                if parent and _depth < 16 else {"env_steps": 0, "wall_time_s": 0.0}
    return steps + int(offset["env_steps"]), float(wall or 0.0) + float(offset["wall_time_s"])


def _read_source(init: dict) -> dict | None:
    """The warm-start source checkpoint ``init['path']`` (relative to the repository root) when it
    is there with the recorded sha256, else None."""
    src = Path(init.get("path", ""))
    if not src.is_absolute() and not src.is_file():
        src = _REPO_ROOT / src
    if not src.is_file() or (init.get("sha256") and hashlib.sha256(src.read_bytes()).hexdigest() != init["sha256"]):
        return None
    import torch  # noqa: PLC0415 - lazy: only chained or old warm-started runs need it

    return torch.load(src, map_location="cpu", weights_only=False)


def plot_runs(run_dirs: list[Path], png_path: Path, window: int = 5, names: list[str] | None = None) -> None:
    """Several runs' learning curves on one figure (trailing means; 0.1 rad solid, 0.05 dashed).

    ``names``: one legend label per run (default: the run directory's name); the legend, one
    entry per run and one per line style, sits below the two panels so it covers no curve.
    """
    import matplotlib  # noqa: PLC0415 - lazy: matplotlib is slow to import

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 - lazy: matplotlib is slow to import
    from matplotlib.lines import Line2D  # noqa: PLC0415 - lazy, as above

    if names is not None and len(names) != len(run_dirs):
        raise ValueError(f"{len(names)} names for {len(run_dirs)} runs")
    legend_rows = (len(run_dirs) + 3 + 1) // 2  # the runs and the three line styles, two columns
    height = 3.8 + 0.17 * legend_rows
    fig, axes = plt.subplots(1, 2, figsize=(10, height), sharey=True)
    # one colour per run: tab10 repeats past ten runs, tab20 gives twenty
    palette = plt.get_cmap("tab10" if len(run_dirs) <= 10 else "tab20")
    handles = []
    for i, run in enumerate(run_dirs):
        rows = list(csv.DictReader((Path(run) / "metrics.csv").open()))
        if not rows:
            continue
        colour = palette(i % palette.N)
        steps0, wall0 = warm_start_offset(Path(run))  # a warm-started run continues its source's axes
        for ax, x in [(axes[0], [(steps0 + float(r["env_steps"])) / 1e6 for r in rows]),
                      (axes[1], [(wall0 + float(r["wall_time_s"])) / 3600 for r in rows])]:
            for key, style in [("success_rate_0.1", "-"), ("success_rate_0.05", "--")]:
                ax.plot(x, rolling_mean([float(r[key]) for r in rows], window), style, color=colour)
        handles.append(Line2D([], [], color=colour, label=names[i] if names else Path(run).name))
    for ax, label in [(axes[0], "env steps (millions)"), (axes[1], "wall time (h, 2-core CPU)")]:
        ax.axhline(BAR_01, color="0.4", ls=":", lw=1)
        ax.axhline(BAR_005, color="0.4", ls=":", lw=1)
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
        ax.set_ylim(-0.02, 1.02)
    axes[0].set_ylabel(f"success at the last step (mean of {window} evals)")
    handles += [Line2D([], [], color="0.3", ls="-", label="success at 0.1 rad"),
                Line2D([], [], color="0.3", ls="--", label="success at 0.05 rad"),
                Line2D([], [], color="0.4", ls=":", label="the bar (0.90 / 0.80)")]
    fig.suptitle("training runs (periodic evaluations on each run's own env, uniform goals)")
    fig.tight_layout(rect=(0, (0.17 * legend_rows + 0.1) / height, 1, 1))
    fig.legend(handles=handles, loc="lower center", ncol=2, fontsize=7, frameon=False)
    fig.savefig(png_path, dpi=110, bbox_inches="tight")  # long run labels widen the legend past the axes
    plt.close(fig)


def plot_by_required_rotation(evaluations: list[tuple[str, dict]], png_path: Path) -> None:
    """Grouped bars of success at 0.1 rad, at 0.05 rad and drops per required-rotation bin.

    Args:
        evaluations: (label, ``policy eval --json`` output with ``by_required_rotation``) pairs,
            one bar colour each; every bar carries its 95 % Wilson interval, every bin its n.
        png_path: the PNG to write.
    """
    import matplotlib  # noqa: PLC0415 - lazy: matplotlib is slow to import

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 - lazy: matplotlib is slow to import

    metrics = [("success_rate_0.1", "success at 0.1 rad"), ("success_rate_0.05", "success at 0.05 rad"),
               ("drop_rate", "cube dropped")]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.8), sharey=True)
    width = 0.8 / max(len(evaluations), 1)
    for i, (label, ev) in enumerate(evaluations):
        bins = ev["by_required_rotation"]
        x = np.arange(len(bins)) + (i - (len(evaluations) - 1) / 2) * width
        for ax, (key, _) in zip(axes, metrics):
            rate = np.array([b[key] for b in bins])
            ci = np.array([b[f"{key}_ci95"] for b in bins])
            ax.bar(x, rate, width, yerr=[rate - ci[:, 0], ci[:, 1] - rate], capsize=2, color=f"C{i}",
                   label=f"{label} (n {ev['episodes']})")
    bins = evaluations[0][1]["by_required_rotation"] if evaluations else []
    ticks = [f"[{b['initial_distance_lo'] / np.pi:.1f}π, {b['initial_distance_hi'] / np.pi:.1f}π)\n"
             f"n {b['episodes']}" for b in bins]
    for ax, (_, title) in zip(axes, metrics):
        ax.set_xticks(np.arange(len(bins)), ticks, fontsize=7)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("rotation the episode asks for (upstream distance at reset)", fontsize=8)
        ax.set_ylim(0, 1.02)
        ax.grid(axis="y", alpha=0.3)
    axes[0].axhline(BAR_01, color="0.4", ls=":", lw=1)
    axes[1].axhline(BAR_005, color="0.4", ls=":", lw=1)
    axes[0].set_ylabel("rate, 95 % Wilson interval")
    handles, labels = axes[0].get_legend_handles_labels()
    axes[1].legend(handles, labels, loc="upper right", fontsize=7)  # the 0.05 rad bars stay low there
    fig.suptitle("where the policies fail: Gymnasium-Robotics HandManipulateBlockRotateZ-v1 by required rotation")
    fig.tight_layout()
    fig.savefig(png_path, dpi=110)
    plt.close(fig)
