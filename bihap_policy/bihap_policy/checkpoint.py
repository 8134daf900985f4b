"""Checkpoints: full training state (resume) and the small inference file (shipping)."""
from __future__ import annotations

import csv
import json
import os
import platform
import random
import time
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

import numpy as np
import torch

from bihap_common.provenance import code_state

_VERSIONED = ("torch", "numpy", "mujoco", "gymnasium", "gymnasium-robotics")


def package_versions() -> dict[str, str]:
    """Versions of the packages a policy's behaviour depends on, plus Python."""
    out = {"python": platform.python_version()}
    for name in _VERSIONED:
        try:
            out[name] = importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            out[name] = "absent"
    return out


def rng_states() -> dict[str, Any]:
    """Python, numpy (global) and torch RNG states."""
    return {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}


def restore_rng_states(d: dict[str, Any]) -> None:
    """Inverse of :func:`rng_states`."""
    random.setstate(d["python"])
    np.random.set_state(d["numpy"])
    torch.set_rng_state(d["torch"])


def atomic_save(obj: Any, path: Path) -> None:
    """``torch.save`` to a temporary file, then rename (never leaves a half-written checkpoint)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def save_policy_file(path: Path, payload: dict, config: dict, metadata: dict,
                     file_format: str = "bihap-policy-v1") -> None:
    """Write the inference-only policy (actor + input pipeline + config + metadata).

    ``file_format``: ``bihap-policy-v1`` for our actors, ``bihap_policy.sb3_actor.SB3_ACTOR_FORMAT``
    for a library learner's (``Policy.load`` builds the matching input pipeline)."""
    atomic_save({"format": file_format, "payload": payload, "config": config, "metadata": metadata}, path)


CONFIG_CHANGES_FILE = "overrides.log"
"""A run's resume-time config changes, one JSON object per line (written by ``train``)."""


def read_config_changes(run_dir: Path) -> list[dict[str, Any]]:
    """The run's resume-time config changes (``{env_steps, wall_time_s, overrides, utc}``), oldest first."""
    log = Path(run_dir) / CONFIG_CHANGES_FILE
    if not log.exists():
        return []
    return [json.loads(x) for x in log.read_text().splitlines() if x.strip()]



SESSIONS_FILE = "sessions.log"
"""One JSON object per training (re)start: env steps, the training code's git revision and
whether its tree was dirty (with a hash of the diff), the time and the start's env-step budget
(written by ``train``)."""


def code_revision(cwd: Path | None = None) -> dict[str, Any]:
    """The git revision of the code that runs, whether the tree is dirty, and the diff's sha256
    (:func:`bihap_common.provenance.code_state`)."""
    return code_state(cwd or Path(__file__).resolve().parent)


def log_session(run_dir: Path, env_steps: int, total_steps: int | None = None) -> None:
    """Append this training start to ``run_dir/sessions.log`` (see :data:`SESSIONS_FILE`);
    ``total_steps``: the budget this start trains to (env steps; lines before session 20 lack it)."""

    line = {"env_steps": int(env_steps), **code_revision(),
            "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    if total_steps is not None:
        line["total_steps"] = int(total_steps)
    with open(Path(run_dir) / SESSIONS_FILE, "a") as f:
        f.write(json.dumps(line) + "\n")


def append_metrics_row(path: Path, fields: list[str], row: dict[str, Any]) -> None:
    """Append one evaluation row to a run's ``metrics.csv`` (the header first when it is new)."""
    path = Path(path)
    new = not path.exists()
    with path.open("a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        if new:
            w.writeheader()
        w.writerow(row)


def read_sessions(run_dir: Path) -> list[dict[str, Any]]:
    """The run's training starts (see :data:`SESSIONS_FILE`), oldest first."""
    log = Path(run_dir) / SESSIONS_FILE
    if not log.exists():
        return []
    return [json.loads(x) for x in log.read_text().splitlines() if x.strip()]
