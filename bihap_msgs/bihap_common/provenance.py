"""Where a number came from: the code's git state and a file's hash (standard library only).

Every experiment, training run and shipped policy records these at its *start*, so a result
names the code that produced it, not a commit made while it ran.
"""
from __future__ import annotations

import hashlib
import subprocess
from pathlib import Path
from typing import Any

#: Paths (from the checkout's top) whose changes are data, not code: the training runs'
#: directories, which a running training rewrites every few minutes (checkpoints, curves).
DATA_PATHS = ("bihap_policy/runs",)


def code_state(cwd: Path | str | None = None) -> dict[str, Any]:
    """``{"revision", "dirty", "diff_sha256"}`` of the git checkout holding ``cwd``.

    revision: the full commit hash ("unknown" outside git); dirty: whether tracked files differ
    from that commit; diff_sha256: the sha256 of ``git diff HEAD`` (None when clean), so two
    dirty runs can be told apart. Changes under :data:`DATA_PATHS` (training runs being written)
    are not code and count for neither.
    """
    where = Path(cwd) if cwd is not None else Path(__file__).resolve().parent

    def git(*args: str) -> str:
        return subprocess.run(["git", *args], capture_output=True, text=True, check=True, cwd=where,
                              timeout=30).stdout

    try:
        rev = git("rev-parse", "HEAD").strip()
        # the whole checkout (every package's code may run), from its top whatever ``cwd`` is
        diff = git("diff", "HEAD", "--", ":(top)", *(f":(top,exclude){d}" for d in DATA_PATHS))
    except (OSError, subprocess.SubprocessError):
        return {"revision": "unknown", "dirty": None, "diff_sha256": None}
    return {"revision": rev, "dirty": bool(diff),
            "diff_sha256": hashlib.sha256(diff.encode()).hexdigest() if diff else None}


def short_revision(cwd: Path | str | None = None) -> str:
    """The revision as a short label: 12 hex digits, ``-dirty`` when tracked files differ
    (what ``git describe --always --dirty --abbrev=12`` prints without tags); "unknown" outside git."""
    state = code_state(cwd)
    if state["revision"] == "unknown":
        return "unknown"
    return state["revision"][:12] + ("-dirty" if state["dirty"] else "")


def sha256_file(path: Path | str) -> str:
    """Hex sha256 of a file's bytes (read in 1 MiB blocks)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
