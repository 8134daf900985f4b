"""Learning-curve plot: success vs env steps and vs wall time, from a run's metrics.csv."""
from __future__ import annotations

import csv
from pathlib import Path


def plot_learning_curve(csv_path: Path, png_path: Path, title: str | None = None) -> None:
    """Write a two-panel PNG (success at 0.1 / 0.05 rad vs env steps and vs wall-clock hours)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(Path(csv_path).open()))
    if not rows:
        return
    steps = [float(r["env_steps"]) / 1e6 for r in rows]
    hours = [float(r["wall_time_s"]) / 3600 for r in rows]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    for ax, x, label in [(axes[0], steps, "env steps (millions)"), (axes[1], hours, "wall time (h, 2-core CPU)")]:
        for key, style in [("success_rate_0.1", "-"), ("success_rate_0.05", "--"), ("train_success", ":")]:
            ax.plot(x, [float(r[key]) for r in rows], style, label=key.replace("_", " "))
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
        ax.set_ylim(-0.02, 1.02)
    axes[0].set_ylabel("success at the last step")
    axes[0].legend(loc="lower right", fontsize=8)
    fig.suptitle(title or f"DDPG+HER on BiHap/RotateZ-v0 ({Path(csv_path).parent.name})")
    fig.tight_layout()
    fig.savefig(png_path, dpi=110)
    plt.close(fig)
