"""Ship a trained checkpoint as the package's default policy, with measured metadata.

``./bihap policy ship --checkpoint RUN/best.pt`` evaluates the checkpoint (standard RotateZ
success over ``--episodes`` unseen seeds, and the Table I/II tracking protocol), then writes
``bihap_policy/data/rotate_z/policy.pt`` (actor + normaliser + config) and ``metadata.json``
(env id/version, training steps and wall time, package versions, evaluation results, the
commands that produced them, and the run's resume-time config changes from ``overrides.log``).
"""
from __future__ import annotations

import datetime as dt
import json
import subprocess
from pathlib import Path

import torch

from bihap_policy.checkpoint import package_versions, read_config_changes, save_policy_file
from bihap_policy.policy import SHIPPED_POLICY, Policy


def _git_revision() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              check=True, cwd=Path(__file__).parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def ship(checkpoint: Path, *, episodes: int = 200, seed: int = 1_000_000, tests: int = 20,
         out: Path = SHIPPED_POLICY, note: str = "") -> dict:
    """Evaluate ``checkpoint`` and write the shipped policy + metadata; returns the metadata."""
    import bihap_sim
    from bihap_policy.config import TrainConfig
    from bihap_policy.rollout import evaluate_policy, make_env
    from bihap_policy.tracking import run_paper_tracking

    d = torch.load(checkpoint, map_location="cpu", weights_only=False)
    if "agent" not in d:
        raise ValueError(f"{checkpoint} is not a training checkpoint (no 'agent')")
    policy = Policy.load(checkpoint)
    cfg = TrainConfig(episode_steps=100)
    envs = [make_env(cfg, goal_mode="uniform") for _ in range(4)]
    success = evaluate_policy(envs, policy.act, episodes, 100, seed)
    tracking = run_paper_tracking(policy.act, tests=tests)
    agent = d["agent"]
    payload = {"actor": {k: v.numpy() for k, v in agent["actor"].items()}, "inputs": agent["inputs"]}
    counters = d["counters"]
    # only the changes the checkpoint was trained under (a best.pt can predate later ones)
    changes = [c for c in read_config_changes(Path(checkpoint).parent)
               if c["env_steps"] <= counters["env_steps"]]
    meta = {
        "env_id": bihap_sim.ENV_ID, "env_version": bihap_sim.ENV_VERSION,
        "base_env": "gymnasium-robotics HandManipulateBlockRotateZ-v1 model",
        "algorithm": "DDPG + HER (future, k=4)" + (" + twin critics" if d["config"].get("twin_critics") else ""),
        "env_steps": counters["env_steps"], "episodes": counters["episodes"], "updates": counters["updates"],
        "training_wall_time_s": round(counters["wall_time_s"], 1), "training_resumes": counters["resumes"],
        "source_checkpoint": str(checkpoint), "shipped_at": dt.datetime.now(dt.timezone.utc).isoformat(),
        "git_revision": _git_revision(), "versions": package_versions(), "note": note,
        "evaluation": {"standard_rotate_z": success,
                       "command": f"./bihap policy eval --checkpoint {checkpoint} --episodes {episodes} --seed {seed} --json"},
        "tracking": {"rows": tracking,
                     "command": f"./bihap policy track --checkpoint {checkpoint} --tests {tests} --json"},
        "train_config": d["config"],
        "train_config_changes": changes,
    }
    save_policy_file(out, payload, d["config"], meta)
    out.with_name("metadata.json").write_text(json.dumps(meta, indent=2) + "\n")
    return meta
