"""Plot several training runs' learning curves side by side (success vs env steps and wall time).

    ./bihap python bihap_policy/scripts/compare_runs.py bihap_policy/runs/A bihap_policy/runs/B \
        --out bihap_policy/doc/runs.png
"""
from __future__ import annotations

import argparse
from pathlib import Path

from bihap_policy.plots import plot_runs


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", type=Path, help="run directories (each with metrics.csv)")
    p.add_argument("--out", type=Path, default=Path("bihap_policy/doc/runs.png"))
    p.add_argument("--window", type=int, default=5, help="trailing-mean window, in evaluations")
    args = p.parse_args()
    missing = [str(r) for r in args.runs if not (r / "metrics.csv").exists()]
    if missing:
        raise SystemExit(f"no metrics.csv in: {', '.join(missing)}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    plot_runs(args.runs, args.out, args.window)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
