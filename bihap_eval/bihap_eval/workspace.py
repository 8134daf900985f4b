"""Where the workspace is and which revision it is at (rclpy-free, standard library only)."""
from __future__ import annotations

import os
import subprocess
from pathlib import Path


def workspace_root() -> Path:
    """The repository root (``BIHAP_ROOT`` when set by ./bihap, else found from this file)."""
    env = os.environ.get("BIHAP_ROOT")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / "bihap").is_file() and (parent / "requirements.lock").is_file():
            return parent
    return Path.cwd()


def git_revision(root: Path | None = None) -> str:
    """``git describe --always --dirty`` of the workspace ('unknown' without git)."""
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty", "--abbrev=12"],
                             cwd=root or workspace_root(), capture_output=True, text=True, timeout=10)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"
