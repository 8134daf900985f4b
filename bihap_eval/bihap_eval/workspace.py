"""Where the workspace is and which revision it is at (rclpy-free; standard library and bihap_common)."""
from __future__ import annotations

import os
from pathlib import Path

from bihap_common.provenance import short_revision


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
    """The workspace's revision label, e.g. ``ab12cd34ef56-dirty`` (:func:`bihap_common.provenance.short_revision`)."""
    return short_revision(root or workspace_root())
