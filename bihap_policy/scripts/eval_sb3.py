"""``policy eval`` for a library learner's model: an SB3 / sb3-contrib ``.zip`` of ``train_sb3.py``
measured by the same code and seeds as our policies (issue 12).

    ./bihap python bihap_policy/scripts/eval_sb3.py --model bihap_policy/runs/cmp_tqc_upstream_s1/last.zip \
        [--episodes 200] [--seed 7000000] [--envs 4] [--json]

The algorithm (tqc or td3) comes from the ``config.json`` beside the model. It runs
``bihap_policy.evaluation.evaluate_standard_task`` on Gymnasium-Robotics'
``HandManipulateBlockRotateZ-v1`` with the deterministic actor: success at 0.1 / 0.05 rad, drops,
final distance, hold fraction and the breakdown by required rotation, each with its 95 % interval
(the keys of ``./bihap policy eval --json``). The default seed is the report block's first, as for
``policy eval``; say which block you measure on.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
from pathlib import Path

from bihap_policy.evaluation import evaluate_standard_task
from bihap_policy.seeds import REPORT_BASE, block_of

_TRAIN_SB3 = Path(__file__).resolve().parent / "train_sb3.py"


def _train_sb3():
    spec = importlib.util.spec_from_file_location("train_sb3", _TRAIN_SB3)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def load_model(path: Path):
    """The model at ``path`` with its algorithm from the run's ``config.json``; (model, train_sb3 module)."""
    cfg_path = path.parent / "config.json"
    if not path.is_file():
        raise FileNotFoundError(f"no model at {path}")
    if not cfg_path.is_file():
        raise FileNotFoundError(f"no config.json beside {path} (the run's algorithm is read from it)")
    algo = json.loads(cfg_path.read_text())["algo"]
    t = _train_sb3()
    if algo not in t.RECIPES:
        raise ValueError(f"{cfg_path}: unknown algo {algo!r}")
    cls = t.TQC if algo == "tqc" else t.TD3
    return cls.load(str(path), env=t.make_env(t.ENV_CFG), device="cpu"), t


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", type=Path, required=True, help="a train_sb3.py model (.zip) in its run dir")
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=REPORT_BASE, help=f"first episode seed (default {REPORT_BASE})")
    ap.add_argument("--envs", type=int, default=4, help="envs stepped together")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    if a.episodes < 1 or a.envs < 1:
        ap.error("--episodes and --envs must be >= 1")
    import torch  # noqa: PLC0415 - lazy: torch is slow to import

    torch.set_num_threads(1)
    try:
        model, t = load_model(a.model)
    except (FileNotFoundError, ValueError, KeyError) as exc:
        print(f"eval_sb3: {exc}", file=sys.stderr)
        return 2
    t0 = time.time()
    stats = evaluate_standard_task(t.policy_fn(model), "upstream", a.episodes, a.seed, a.envs)
    stats.update({"seed_block": block_of(a.seed), "checkpoint": str(a.model), "env_steps": int(model.num_timesteps),
                  "wall_time_s": round(time.time() - t0, 1)})
    if a.json:
        print(json.dumps(stats))
    else:
        for k, v in stats.items():
            print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
