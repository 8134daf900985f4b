"""``./bihap policy eval|select|runs``: evaluate and choose checkpoints (default: the shipped policy).

- ``eval``: the standard RotateZ task (Gymnasium-Robotics' ``HandManipulateBlockRotateZ-v1``
  with ``--env upstream``, the default; ``BiHap/RotateZ-v0`` as that task with ``--env bihap``),
  N episodes of 100 steps with seeds from ``--seed`` on (default: the report block of
  :mod:`bihap_policy.seeds`): success at 0.1 and 0.05 rad, drops, final distance, hold
  fraction, each with a 95 % interval (:mod:`bihap_policy.evaluation`).
- ``select``: score candidate checkpoints on the selection seed block and choose one
  (:func:`bihap_policy.ship.select`). ``./bihap policy select`` runs it from
  ``bihap_eval.experiments.policy_tracking.select_main``, which can add a tracking term
  (``--tracking-tests``, on selection-block seeds).
- ``runs``: every training run directory at a glance (learner, env steps, last and best periodic
  evaluations, the ``STATUS.md`` state, whether a process trains it now, the resume command;
  :mod:`bihap_policy.run_dirs`).

``./bihap policy track`` and ``./bihap policy ship`` measure the paper's Table I/II tracking as
well, so they live with that experiment (``bihap_eval.experiments.policy_tracking``), which
depends on this package and not the other way round.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from bihap_policy.evaluation import evaluate_standard_task
from bihap_policy.policy import Policy, PolicyLoadError
from bihap_policy.seeds import REPORT_BASE, SELECTION_BASE, block_of
from bihap_policy.ship import select


def _load(path: str | None):
    try:
        return Policy.load(Path(path) if path else None)
    except PolicyLoadError as exc:
        print(f"bihap policy: {exc}", file=sys.stderr)
        raise SystemExit(2) from exc


def cmd_eval(args: argparse.Namespace) -> int:
    import torch  # noqa: PLC0415 - lazy: torch is slow to import

    torch.set_num_threads(1)

    policy = _load(args.checkpoint)
    t0 = time.time()
    stats = evaluate_standard_task(policy.act, args.env, args.episodes, args.seed, args.envs)
    stats.update({"seed_block": block_of(args.seed), "checkpoint": args.checkpoint or "shipped",
                  "wall_time_s": round(time.time() - t0, 1)})
    if args.json:
        print(json.dumps(stats))
    else:
        for k, v in stats.items():
            if k != "by_required_rotation":
                print(f"{k}: {v}")
        print("by required rotation (initial upstream distance, rad): episodes, success at 0.1 / 0.05 rad, drops")
        for b in stats["by_required_rotation"]:
            lo, hi = b["success_rate_0.1_ci95"]
            print(f"  [{b['initial_distance_lo']:.2f}, {b['initial_distance_hi']:.2f}): {b['episodes']}, "
                  f"{b['success_rate_0.1']:.2f} [{lo:.2f}, {hi:.2f}] / {b['success_rate_0.05']:.2f}, "
                  f"{b['drop_rate']:.2f}")
    return 0


def cmd_select(args: argparse.Namespace, **tracking: object) -> int:
    """``select`` on parsed ``args`` (:func:`add_select_arguments`); ``tracking``: the tracking-term
    keywords of :func:`bihap_policy.ship.select` (``./bihap policy select --tracking-tests`` passes
    them from ``bihap_eval``)."""
    import torch  # noqa: PLC0415 - lazy: torch is slow to import

    torch.set_num_threads(1)

    try:
        result = select([Path(c) for c in args.candidates], episodes=args.episodes, seed=args.seed,
                        workers=args.workers, **tracking)
    except (FileNotFoundError, ValueError) as exc:
        print(f"bihap policy select: {exc}", file=sys.stderr)
        return 2
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result["winner"]) if args.json
          else f"chosen: {result['winner']['checkpoint']} ({result['reason']}); "
          f"written to {args.out}")
    return 0


def add_select_arguments(c: argparse.ArgumentParser) -> None:
    """The options of ``select`` (shared with ``bihap_eval``'s ``./bihap policy select``)."""
    c.add_argument("--candidates", nargs="+", required=True)
    c.add_argument("--episodes", type=int, default=200)
    c.add_argument("--seed", type=int, default=SELECTION_BASE)
    c.add_argument("--workers", type=int, default=1,
                   help="candidates scored at a time, one process and one torch thread each (scores do not "
                        "depend on it)")
    c.add_argument("--out", required=True, help="selection JSON (all candidates' scores, the winner, the rule)")
    c.add_argument("--json", action="store_true")


def cmd_runs(args: argparse.Namespace) -> int:
    """Exit 0; 1 when some run could not be read (the others are listed); 2 for bad arguments."""
    from bihap_policy import run_dirs  # noqa: PLC0415 - only this subcommand needs it

    try:
        dirs = [Path(d) for d in args.run_dirs] if args.run_dirs else run_dirs.list_runs(Path(args.root))
    except OSError as exc:
        print(f"bihap policy runs: {exc}", file=sys.stderr)
        return 2
    missing = [str(d) for d in dirs if not (d / "config.json").is_file()]
    if missing:
        print(f"bihap policy runs: not a run directory (no config.json): {', '.join(missing)}", file=sys.stderr)
        return 2
    procs = run_dirs.training_processes()
    summaries, failed = [], 0
    for d in dirs:
        try:
            summaries.append(run_dirs.summarize(d, procs))
        except Exception as exc:  # noqa: BLE001 - one unreadable run (a half-written file) must not hide the rest
            print(f"bihap policy runs: {d}: cannot read it: {exc!r}", file=sys.stderr)
            failed += 1
    if args.json:
        print(json.dumps([s.as_dict() for s in summaries]))
    else:
        print(run_dirs.table(summaries))
        for s in summaries:
            if s.state.startswith("must continue") and not s.training_now:
                print(f"resume {s.name}: {s.resume}")
    return 1 if failed else 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bihap policy", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("eval", help="success rates on standard RotateZ goals")
    e.add_argument("--checkpoint", help="policy.pt, a training checkpoint or a train_sb3.py model .zip "
                                        "(default: shipped policy)")
    e.add_argument("--env", choices=("upstream", "bihap"), default="upstream",
                   help="upstream: Gymnasium-Robotics HandManipulateBlockRotateZ-v1 itself; "
                        "bihap: BiHap/RotateZ-v0 configured as that task (same episodes)")
    e.add_argument("--episodes", type=int, default=200)
    e.add_argument("--seed", type=int, default=REPORT_BASE,
                   help=f"first episode seed (default {REPORT_BASE}: the report block, used by no "
                        "training, periodic evaluation or selection)")
    e.add_argument("--envs", type=int, default=4, help="environments stepped together (batched inference)")
    e.add_argument("--json", action="store_true")
    c = sub.add_parser("select", help="score candidate checkpoints on the selection seed block, choose one "
                                      "(./bihap policy select adds --tracking-tests)")
    add_select_arguments(c)
    r = sub.add_parser("runs", help="training run directories at a glance (state, progress, resume command)")
    r.add_argument("run_dirs", nargs="*", help="run directories (default: every one under --root)")
    r.add_argument("--root", default="bihap_policy/runs")
    r.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    return {"eval": cmd_eval, "select": cmd_select, "runs": cmd_runs}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
