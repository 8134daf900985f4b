"""``./bihap policy eval|track``: evaluate a checkpoint (default: the shipped policy).

- ``eval``: the standard RotateZ task (Gymnasium-Robotics' ``HandManipulateBlockRotateZ-v1``
  with ``--env upstream``, the default; ``BiHap/RotateZ-v0`` as that task with ``--env bihap``),
  N episodes of 100 steps with seeds from ``--seed`` on (default: the report block of
  :mod:`bihap_policy.seeds`): success at 0.1 and 0.05 rad, drops, final distance, hold
  fraction, each with a 95 % interval (:mod:`bihap_policy.evaluation`).
- ``track``: the paper's Table I/II tracking protocol (bihap_policy.tracking).
- ``ship``: evaluate a training checkpoint and install it as the shipped policy (bihap_policy.ship).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from bihap_policy.seeds import REPORT_BASE, SELECTION_BASE


def _load(path: str | None):
    from bihap_policy.policy import Policy, PolicyLoadError

    try:
        return Policy.load(Path(path) if path else None)
    except PolicyLoadError as exc:
        print(f"bihap policy: {exc}", file=sys.stderr)
        raise SystemExit(2) from exc


def cmd_eval(args: argparse.Namespace) -> int:
    import torch

    torch.set_num_threads(1)
    from bihap_policy.evaluation import evaluate_standard_task
    from bihap_policy.seeds import block_of

    policy = _load(args.checkpoint)
    t0 = time.time()
    stats = evaluate_standard_task(policy.act, args.env, args.episodes, args.seed, args.envs)
    stats.update({"seed_block": block_of(args.seed), "checkpoint": args.checkpoint or "shipped",
                  "wall_time_s": round(time.time() - t0, 1)})
    if args.json:
        print(json.dumps(stats))
    else:
        for k, v in stats.items():
            print(f"{k}: {v}")
    return 0


def cmd_track(args: argparse.Namespace) -> int:
    import torch

    torch.set_num_threads(1)
    from bihap_policy.tracking import run_paper_tracking

    policy = _load(args.checkpoint)
    rows = run_paper_tracking(policy.act, tests=args.tests, steps=args.steps, seed=args.seed,
                              progress=not args.json)
    if args.json:
        print(json.dumps(rows))
    else:
        for r in rows:
            print(f"{r['waveform']:6s} A={r['amplitude']:.2f} w={r['omega']:.2f}  ours={r['ours']}  paper={r['paper']}")
    return 0


def cmd_ship(args: argparse.Namespace) -> int:
    import torch

    torch.set_num_threads(1)
    from bihap_policy.ship import ship

    meta = ship(Path(args.checkpoint), episodes=args.episodes, seed=args.seed, tests=args.tests, note=args.note,
                selection=Path(args.selection) if args.selection else None)
    print(json.dumps({"standard_rotate_z": meta["evaluation"]["standard_rotate_z"],
                      "tracking": [{k: r[k] for k in ("waveform", "amplitude", "omega", "ours", "paper")}
                                   for r in meta["tracking"]["rows"]]}))
    return 0


def cmd_select(args: argparse.Namespace) -> int:
    import torch

    torch.set_num_threads(1)
    from bihap_policy.ship import select

    result = select([Path(c) for c in args.candidates], episodes=args.episodes, seed=args.seed)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result["winner"]) if args.json else f"chosen: {result['winner']['checkpoint']} ({result['reason']}); "
          f"written to {args.out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bihap policy", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("eval", help="success rates on standard RotateZ goals")
    e.add_argument("--checkpoint", help="policy.pt or a training checkpoint (default: shipped policy)")
    e.add_argument("--env", choices=("upstream", "bihap"), default="upstream",
                   help="upstream: Gymnasium-Robotics HandManipulateBlockRotateZ-v1 itself; "
                        "bihap: BiHap/RotateZ-v0 configured as that task (same episodes)")
    e.add_argument("--episodes", type=int, default=200)
    e.add_argument("--seed", type=int, default=REPORT_BASE,
                   help=f"first episode seed (default {REPORT_BASE}: the report block, used by no "
                        "training, periodic evaluation or selection)")
    e.add_argument("--envs", type=int, default=4, help="environments stepped together (batched inference)")
    e.add_argument("--json", action="store_true")
    t = sub.add_parser("track", help="the paper's Table I/II tracking tests")
    t.add_argument("--checkpoint")
    t.add_argument("--tests", type=int, default=20)
    t.add_argument("--steps", type=int, default=250, help="control steps per test (0.04 s each)")
    t.add_argument("--seed", type=int, default=2_000_000)
    t.add_argument("--json", action="store_true")
    c = sub.add_parser("select", help="score candidate checkpoints on the selection seed block, choose one")
    c.add_argument("--candidates", nargs="+", required=True)
    c.add_argument("--episodes", type=int, default=200)
    c.add_argument("--seed", type=int, default=SELECTION_BASE)
    c.add_argument("--out", required=True, help="selection JSON (all candidates' scores, the winner, the rule)")
    c.add_argument("--json", action="store_true")
    s = sub.add_parser("ship", help="evaluate a training checkpoint and install it as the shipped policy")
    s.add_argument("--checkpoint", required=True)
    s.add_argument("--selection", help="the `policy select` JSON that chose this checkpoint")
    s.add_argument("--episodes", type=int, default=200)
    s.add_argument("--tests", type=int, default=20)
    s.add_argument("--seed", type=int, default=REPORT_BASE, help="first report-block seed")
    s.add_argument("--note", default="")
    args = p.parse_args(argv)
    return {"eval": cmd_eval, "track": cmd_track, "ship": cmd_ship, "select": cmd_select}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
