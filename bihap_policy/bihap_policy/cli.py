"""``./bihap policy eval|track``: evaluate a checkpoint (default: the shipped policy).

- ``eval``: standard RotateZ goals (uniform yaw), N episodes of 100 steps with seeds from
  ``--seed`` on (training never uses seeds >= 10^6), success at the last step at 0.1 and
  0.05 rad.
- ``track``: the paper's Table I/II tracking protocol (bihap_policy.tracking).
- ``ship``: evaluate a training checkpoint and install it as the shipped policy (bihap_policy.ship).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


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
    from bihap_policy.config import TrainConfig
    from bihap_policy.rollout import evaluate_policy, make_env

    policy = _load(args.checkpoint)
    cfg = TrainConfig(episode_steps=100)
    envs = [make_env(cfg, goal_mode="uniform") for _ in range(args.envs)]
    t0 = time.time()
    stats = evaluate_policy(envs, policy.act, args.episodes, 100, args.seed)
    stats.update({"seed": args.seed, "checkpoint": args.checkpoint or "shipped", "wall_time_s": round(time.time() - t0, 1)})
    print(json.dumps(stats) if args.json else "\n".join(f"{k}: {v}" for k, v in stats.items()))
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

    meta = ship(Path(args.checkpoint), episodes=args.episodes, seed=args.seed, tests=args.tests, note=args.note)
    print(json.dumps({"standard_rotate_z": meta["evaluation"]["standard_rotate_z"],
                      "tracking": [{k: r[k] for k in ("waveform", "amplitude", "omega", "ours", "paper")}
                                   for r in meta["tracking"]["rows"]]}))
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bihap policy", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("eval", help="success rates on standard RotateZ goals")
    e.add_argument("--checkpoint", help="policy.pt or a training checkpoint (default: shipped policy)")
    e.add_argument("--episodes", type=int, default=200)
    e.add_argument("--seed", type=int, default=1_000_000, help="first episode seed (>= 10^6: unused in training)")
    e.add_argument("--envs", type=int, default=4, help="environments stepped together (batched inference)")
    e.add_argument("--json", action="store_true")
    t = sub.add_parser("track", help="the paper's Table I/II tracking tests")
    t.add_argument("--checkpoint")
    t.add_argument("--tests", type=int, default=20)
    t.add_argument("--steps", type=int, default=250, help="control steps per test (0.04 s each)")
    t.add_argument("--seed", type=int, default=2_000_000)
    t.add_argument("--json", action="store_true")
    s = sub.add_parser("ship", help="evaluate a training checkpoint and install it as the shipped policy")
    s.add_argument("--checkpoint", required=True)
    s.add_argument("--episodes", type=int, default=200)
    s.add_argument("--tests", type=int, default=20)
    s.add_argument("--seed", type=int, default=5_000_000,
                   help="first evaluation seed (training uses none >= 10^6; periodic evaluations use 10^6 + k)")
    s.add_argument("--note", default="")
    args = p.parse_args(argv)
    return {"eval": cmd_eval, "track": cmd_track, "ship": cmd_ship}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
