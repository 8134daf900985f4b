"""Checkpoints: full training state (resume) and the small inference file (shipping)."""
from __future__ import annotations

import json

import os
import platform
import random
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

import numpy as np
import torch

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


def save_policy_file(path: Path, payload: dict, config: dict, metadata: dict) -> None:
    """Write the inference-only policy (actor + normaliser + config + metadata)."""
    atomic_save({"format": "bihap-policy-v1", "payload": payload, "config": config, "metadata": metadata}, path)


CONFIG_CHANGES_FILE = "overrides.log"
"""A run's resume-time config changes, one JSON object per line (written by ``train``)."""


def read_config_changes(run_dir: Path) -> list[dict[str, Any]]:
    """The run's resume-time config changes (``{env_steps, wall_time_s, overrides, utc}``), oldest first."""
    log = Path(run_dir) / CONFIG_CHANGES_FILE
    if not log.exists():
        return []
    return [json.loads(x) for x in log.read_text().splitlines() if x.strip()]

