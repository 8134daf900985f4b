"""Plot several training runs' learning curves side by side (success vs env steps and wall time),
and optionally write them as one CSV with a 95 % interval on every point.

    ./bihap python bihap_policy/scripts/compare_runs.py bihap_policy/runs/A bihap_policy/runs/B \
        --out bihap_policy/doc/runs.png [--csv bihap_policy/doc/runs.csv]

CSV columns: run, learner, env_steps, wall_time_s, episodes (of that periodic evaluation),
success_0.1 with its 95 % Wilson interval (lo/hi), the same at 0.05 rad. ``learner`` comes from the
run's ``config.json`` (SB3 runs name theirs; our trainer's runs are "bihap_policy DDPG+HER", with
" + Next-Future S" when the run relabels a share S from the next step and " + goal-relative
quaternion" when its inputs carry q_g * conj(q_c), " + drop penalty P" when it trains with one,
" + tiered reward" / " + precision bonus" with those rewards, " + warm start at N" when it continued another run's
checkpoint of N env steps). A warm-started run's env steps and wall time continue its source's
(``plots.warm_start_offset``), so every curve is on one axis.

It also prints, per run, the best periodic success at 0.05 rad (with its interval) and the **last
slope**: the least-squares slope of success at 0.05 rad on env steps over the run's last
``--slope-last`` evaluations (per million env steps, with its standard error), and what +0.05 of
success would cost at that slope (env steps; "-" where the slope is not positive). Issue 12 asks
for it when its curves stop rising.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path

from bihap_policy.evaluation import rate_interval
from bihap_policy.plots import plot_runs, warm_start_offset
from bihap_policy.run_dirs import learner_name

CSV_FIELDS = ["run", "learner", "env_steps", "wall_time_s", "episodes", "success_0.1", "success_0.1_lo",
              "success_0.1_hi", "success_0.05", "success_0.05_lo", "success_0.05_hi"]


def legend_name(run: Path) -> str:
    """The learner's name shortened for a legend ("ours" for our trainer) and the run's seed."""
    config = json.loads((run / "config.json").read_text())
    return f"{learner_name(run).replace('bihap_policy DDPG+HER', 'ours (DDPG+HER)')}, seed {config.get('seed', '?')}"


def curve_rows(run: Path) -> list[dict]:
    """One CSV row per periodic evaluation of ``run``."""
    config = json.loads((run / "config.json").read_text())
    steps0, wall0 = warm_start_offset(run)
    learner = learner_name(run)
    n = int(config.get("eval_episodes") or 0)
    out = []
    for r in csv.DictReader((run / "metrics.csv").open()):
        row = {"run": run.name, "learner": learner, "env_steps": steps0 + int(float(r["env_steps"])),
               "wall_time_s": round(wall0 + float(r["wall_time_s"]), 1), "episodes": n}
        for thr in ("0.1", "0.05"):
            rate = float(r[f"success_rate_{thr}"])
            lo, hi = rate_interval(round(rate * n), n) if n else (float("nan"), float("nan"))
            row.update({f"success_{thr}": rate, f"success_{thr}_lo": round(lo, 4), f"success_{thr}_hi": round(hi, 4)})
        out.append(row)
    return out


def last_slope(rows: list[dict], last: int, key: str = "success_0.05") -> dict:
    """Least-squares slope of ``key`` on env steps over the last ``last`` rows of one run.

    Returns ``slope_per_m`` (success per million env steps), ``se_per_m`` (its standard error from
    the residuals; nan with fewer than 3 rows), ``steps_per_005`` (env steps per +0.05 at that
    slope; inf where it is not positive) and ``n`` (rows used).
    """
    tail = rows[-last:]
    n = len(tail)
    if n < 2:
        return {"slope_per_m": math.nan, "se_per_m": math.nan, "steps_per_005": math.inf, "n": n}
    x = [r["env_steps"] / 1e6 for r in tail]
    y = [float(r[key]) for r in tail]
    mx, my = sum(x) / n, sum(y) / n
    sxx = sum((xi - mx) ** 2 for xi in x)
    slope = sum((xi - mx) * (yi - my) for xi, yi in zip(x, y)) / sxx
    resid = [yi - (my + slope * (xi - mx)) for xi, yi in zip(x, y)]
    se = math.sqrt(sum(e * e for e in resid) / (n - 2) / sxx) if n > 2 else math.nan
    return {"slope_per_m": slope, "se_per_m": se, "steps_per_005": 0.05 / slope * 1e6 if slope > 0 else math.inf,
            "n": n}


def summary_lines(runs: list[Path], last: int) -> list[str]:
    """A Markdown table: per run, its best periodic 0.05 rad rate and its last slope."""
    out = ["| run | learner | best 0.05 rad [95 %] at env steps | last slope per 1 M steps ± SE (evals) "
           "| env steps per +0.05 |", "|---|---|---|---|---:|"]
    for run in runs:
        rows = curve_rows(run)
        if not rows:
            continue
        best = max(rows, key=lambda r: r["success_0.05"])
        sl = last_slope(rows, last)
        cost = f"{sl['steps_per_005']:,.0f}" if math.isfinite(sl["steps_per_005"]) else "-"
        out.append(f"| {run.name} | {best['learner']} | {best['success_0.05']:.2f} [{best['success_0.05_lo']:.2f}, "
                   f"{best['success_0.05_hi']:.2f}] at {best['env_steps']:,} | {sl['slope_per_m']:+.3f} ± "
                   f"{sl['se_per_m']:.3f} ({sl['n']}) | {cost} |")
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", type=Path, help="run directories (each with metrics.csv and config.json)")
    p.add_argument("--out", type=Path, default=Path("bihap_policy/doc/runs.png"))
    p.add_argument("--csv", type=Path, help="also write the curves as one CSV with 95 % intervals")
    p.add_argument("--window", type=int, default=5, help="trailing-mean window, in evaluations")
    p.add_argument("--slope-last", type=int, default=6, help="evaluations the last slope is fitted on")
    args = p.parse_args()
    if args.slope_last < 2:
        p.error("--slope-last must be >= 2")
    missing = [str(r) for r in args.runs if not (r / "metrics.csv").exists()]
    if missing:
        raise SystemExit(f"no metrics.csv in: {', '.join(missing)}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    plot_runs(args.runs, args.out, args.window, names=[legend_name(r) for r in args.runs])
    print(f"wrote {args.out}")
    if args.csv:
        rows = [row for run in args.runs for row in curve_rows(run)]
        args.csv.parent.mkdir(parents=True, exist_ok=True)
        with args.csv.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=CSV_FIELDS)
            w.writeheader()
            w.writerows(rows)
        print(f"wrote {args.csv} ({len(rows)} evaluations)")
    print("\n".join(summary_lines(args.runs, args.slope_last)))


if __name__ == "__main__":
    main()
