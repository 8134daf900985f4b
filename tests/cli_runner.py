"""Run a ``./bihap`` command the way a user does, in its own process group (for tests).

On a hang the whole group is killed (the command's node processes included), so no node
outlives the test that started it.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = ROOT / "tools" / "commands.py"


def run_json(args: list[str], timeout: float) -> dict:
    """``./bihap ARGS`` (which must print one JSON object last on stdout): that object.

    Fails the calling test with the last stderr lines unless the exit code is 0.
    """
    proc = subprocess.Popen([sys.executable, str(COMMANDS), *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    assert proc.returncode == 0, err[-4000:]
    return json.loads(out.strip().splitlines()[-1])
