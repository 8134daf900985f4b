#!/usr/bin/env python3
"""The ``./bihap`` command table: one row per command, each a package's ``main(argv)``.

``./bihap COMMAND [ARGS...]`` runs ``tools/setup_env.py``, which handles ``setup``,
``python`` and ``shell`` itself (they need no environment, or replace the process) and
runs this file with the environment's Python for every other command. A row is
``"module:function"``; the module is imported only when its command runs, so the
packages stay independent of each other and ``./bihap --help`` works before the
environment exists (this file imports only the standard library at import time).

A command function has the signature ``main(argv: list[str] | None = None) -> int | None``:
it gets the arguments after the command's name (``sys.argv`` is also set to
``["bihap COMMAND", *argv]`` for argparse), and returns the exit code (None = 0).
A row may name two words (``policy ship``): it is chosen before the one-word row.
"""
from __future__ import annotations

import importlib
import os
import sys
from pathlib import Path
from typing import Callable, NamedTuple, Sequence

ROOT = Path(__file__).resolve().parent.parent


class Command(NamedTuple):
    """One row of the command table."""

    target: str  #: "module:function", or "" for the commands tools/setup_env.py handles
    summary: str  #: one line for --help


#: name -> Command. Keep the summaries to one short line.
COMMANDS: dict[str, Command] = {
    "demo": Command("bihap_eval.demo:main",
                    "the whole closed loop with an emulated device and a simulated operator, recorded and reported"),
    "test": Command("commands:cmd_test",
                    "run the whole test suite (ruff, then pytest over <pkg>/test and tests/); extra args go to pytest"),
    "setup": Command("", "create/update the environment and build the workspace [--rebuild] [--reinstall]"),
    "run": Command("commands:cmd_run",
                   "run PKG EXE [ARGS...] like `ros2 run` (ament index lookup), e.g. --ros-args -p k:=v"),
    "shell": Command("", "an interactive shell with the environment active"),
    "python": Command("", "the environment's Python with the workspace sourced (scripts, quick checks)"),
    "train": Command("bihap_policy.train:main", "train the DDPG+HER policy"),
    "policy": Command("bihap_policy.cli:main",
                      "evaluate and select policy checkpoints, list training runs (eval, select, runs)"),
    "policy track": Command("bihap_eval.experiments.policy_tracking:track_main",
                            "the paper's Table I/II tracking tests in-process, JSON rows"),
    "policy select": Command("bihap_eval.experiments.policy_tracking:select_main",
                             "score candidate checkpoints on the selection block and choose one [--tracking-tests N]"),
    "policy ship": Command("bihap_eval.experiments.policy_tracking:ship_main",
                           "evaluate the selected checkpoint once (report block) and install it as the shipped policy"),
    "record": Command("bihap_eval.bags.record_cli:main", "record topics to an MCAP rosbag2"),
    "play": Command("bihap_eval.bags.play_cli:main", "replay a recorded bag"),
    "metrics": Command("bihap_eval.bags.metrics_cli:main", "compute metrics offline from a bag"),
    "experiment": Command("bihap_eval.experiments.cli:main",
                          "run the paper's experiments (over the ROS graph by default)"),
    "report": Command("bihap_eval.report:main", "write a report beside the paper's numbers"),
    "station": Command("bihap_eval.station.cli:main",
                       "a person plays the game in a browser [--device none|emulated|serial://...]; prints the URL"),
}


class CommandError(RuntimeError):
    """A user-facing error: printed as one line, exit code 2."""


def print_help(file=None) -> None:
    """Print the usage and the command table."""
    out = file or sys.stdout
    width = max(len(n) for n in COMMANDS)
    print("usage: ./bihap COMMAND [ARGS...]\n", file=out)
    print("Bi-Hap: bi-directional haptic in-hand telemanipulation on ROS 2 Jazzy.", file=out)
    print("The first run creates the environment in .bihap/ (a few minutes); later runs reuse it.\n",
          file=out)
    print("commands:", file=out)
    for name, cmd in COMMANDS.items():
        print(f"  {name:<{width}}  {cmd.summary}", file=out)
    print("\n`./bihap COMMAND --help` for a command's options.", file=out)


def lookup(argv: Sequence[str]) -> tuple[str, Command, list[str]] | None:
    """The row for ``argv`` (two-word rows first) and the remaining arguments; None if unknown."""
    if len(argv) >= 2 and f"{argv[0]} {argv[1]}" in COMMANDS:
        name = f"{argv[0]} {argv[1]}"
        return name, COMMANDS[name], list(argv[2:])
    if argv and argv[0] in COMMANDS:
        return argv[0], COMMANDS[argv[0]], list(argv[1:])
    return None


def load(target: str) -> Callable:
    """Import ``"module:function"`` (``commands`` is this file)."""
    module_name, _, func_name = target.partition(":")
    if module_name == "commands":  # this file, however it was loaded (script, import, spec)
        return globals()[func_name]
    return getattr(importlib.import_module(module_name), func_name)


def call(func: Callable, prog: str, argv: list[str]) -> int:
    """Call a command function with the convention of this module; return the exit code."""
    sys.argv = [prog, *argv]
    result = func(argv)
    if result is None:
        return 0
    if isinstance(result, bool):
        return 0 if result else 1
    return int(result) if isinstance(result, int) else 0


# ------------------------------------------------------------------ the developer commands
def cmd_run(argv: list[str]) -> int:
    """``bihap run PKG EXE [ARGS...]``: exec the executable (ARGS, --ros-args included)."""
    if len(argv) < 2 or argv[0] in ("-h", "--help"):
        print("usage: bihap run PACKAGE EXECUTABLE [ARGS...] [--ros-args ...]\n"
              "  e.g. ./bihap run bihap_eval reference_generator --ros-args -p waveform:=square")
        return 0 if argv[:1] in (["-h"], ["--help"]) else 2
    from bihap_eval.graph.runner import ExecutableNotFound, resolve_executable  # noqa: PLC0415 - env only

    try:
        path = resolve_executable(argv[0], argv[1])
    except ExecutableNotFound as exc:
        raise CommandError(str(exc)) from None
    sys.stdout.flush()
    os.execv(str(path), [str(path), *argv[2:]])
    return 0  # not reached


def _has_path_arg(args: Sequence[str]) -> bool:
    """True when the pytest args name test paths (then they replace the defaults)."""
    skip_next = False
    value_opts = {"-k", "-m", "-p", "-o", "-c", "--timeout", "--maxfail", "--rootdir",
                  "--confcutdir", "--basetemp", "--deselect", "--ignore", "-W", "--durations"}
    for arg in args:
        if skip_next:
            skip_next = False
            continue
        if arg in value_opts:
            skip_next = True
            continue
        if arg.startswith("-"):
            continue
        if "::" in arg or Path(arg.split("::")[0]).exists():
            return True
    return False


def test_paths(root: Path) -> list[str]:
    """Every package's ``test/`` folder and the cross-package ``tests/`` folder."""
    paths = [str(p.parent / "test") for p in sorted(root.glob("*/package.xml"))
             if (p.parent / "test").is_dir()]
    if (root / "tests").is_dir():
        paths.append(str(root / "tests"))
    return paths


def run_ruff(root: Path) -> int:
    """``ruff check`` over the workspace (configuration: ruff.toml); its exit code."""
    import subprocess  # noqa: PLC0415 - only the test command needs it

    ruff = Path(sys.executable).with_name("ruff")
    cmd = [str(ruff) if ruff.exists() else "ruff", "check", "--quiet", str(root)]
    print("bihap test: " + " ".join(cmd[1:]), flush=True)
    try:
        return subprocess.run(cmd, cwd=root, check=False).returncode
    except FileNotFoundError:
        print("bihap test: ruff is not installed in the environment (requirements.lock)", file=sys.stderr)
        return 2


def cmd_test(argv: list[str]) -> int:
    """``bihap test [PYTEST ARGS...]``: ruff, then the full suite; exit 0 when nothing was collected.

    With test paths in the arguments only those run, and ruff is skipped (a focused run).
    """
    import pytest  # noqa: PLC0415 - in the environment only

    args = list(argv)
    focused = _has_path_arg(args)
    if not focused:
        rc = run_ruff(ROOT)
        if rc != 0:
            print("bihap test: ruff check failed; fix the findings above (`./bihap python -m ruff check --fix .` "
                  "fixes some)", file=sys.stderr)
            return rc
        args += test_paths(ROOT)
    args = ["-c", str(ROOT / "pytest.ini"), "--rootdir", str(ROOT), *args]
    rc = int(pytest.main(args))
    if rc == int(pytest.ExitCode.NO_TESTS_COLLECTED):
        print("bihap test: no tests were collected (pytest exit 5); treating as success")
        return 0
    return rc


def main(argv: list[str] | None = None) -> int:
    """Dispatch ``argv`` (without the program name) to a command."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print_help()
        return 0
    found = lookup(argv)
    if found is None or not found[1].target:
        what = "is handled by ./bihap (tools/setup_env.py)" if found else "is unknown"
        print(f"bihap: command {argv[0]!r} {what}; `./bihap --help` lists them", file=sys.stderr)
        return 2
    name, command, rest = found
    try:
        return call(load(command.target), f"bihap {name}", rest)
    except CommandError as exc:
        print(f"bihap {name}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
