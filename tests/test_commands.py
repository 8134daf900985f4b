"""The ./bihap command table (tools/commands.py): every row resolves, two-word rows win."""
from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _commands():
    spec = importlib.util.spec_from_file_location("bihap_commands", ROOT / "tools" / "commands.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


COMMANDS = _commands()


@pytest.mark.parametrize("name", sorted(COMMANDS.COMMANDS))
def test_every_command_row_names_a_function_that_exists(name: str):
    target = COMMANDS.COMMANDS[name].target
    if not target:  # handled by tools/setup_env.py before the environment is entered
        assert name in ("setup", "shell", "python")
        return
    func = COMMANDS.load(target)
    assert callable(func), target


def test_two_word_rows_are_chosen_before_the_one_word_row():
    name, cmd, rest = COMMANDS.lookup(["policy", "ship", "--checkpoint", "x.pt"])
    assert name == "policy ship" and rest == ["--checkpoint", "x.pt"]
    name, cmd, rest = COMMANDS.lookup(["policy", "select", "--tracking-tests", "10"])
    assert (name, cmd.target) == ("policy select", "bihap_eval.experiments.policy_tracking:select_main")
    name, cmd, rest = COMMANDS.lookup(["policy", "eval", "--episodes", "5"])
    assert name == "policy" and rest == ["eval", "--episodes", "5"]
    assert COMMANDS.lookup(["no-such-command"]) is None


def test_help_needs_only_the_standard_library_and_unknown_commands_exit_2():
    # the system Python (no venv, no workspace): ./bihap --help works before setup
    out = subprocess.run(["python3", str(ROOT / "tools" / "commands.py"), "--help"], capture_output=True,
                         text=True, timeout=30, env={"PATH": "/usr/bin:/bin"})
    assert out.returncode == 0 and "policy ship" in out.stdout
    bad = subprocess.run([sys.executable, str(ROOT / "tools" / "commands.py"), "frobnicate"], capture_output=True,
                         text=True, timeout=30)
    assert bad.returncode == 2 and "unknown" in bad.stderr
