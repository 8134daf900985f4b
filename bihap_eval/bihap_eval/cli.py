"""The ``bihap`` command line: one table of subcommands, each a lazily imported function.

``./bihap COMMAND [ARGS...]`` (see ``tools/setup_env.py``) makes the environment
current and then runs ``python -m bihap_eval.cli COMMAND [ARGS...]`` inside it.

A subcommand is ``"module:function"``; the function is imported only when that
subcommand runs, so packages add subcommands here without importing each other.
Convention for a subcommand function::

    def main(argv: list[str] | None = None) -> int | None

It gets the arguments after the subcommand name (``sys.argv`` is also set to
``["bihap COMMAND", *argv]`` for argparse users); its return value is the exit code.
This module imports only the standard library at import time: ``./bihap --help``
runs it before the environment exists.
"""
from __future__ import annotations

import importlib
import inspect
import os
import sys
from pathlib import Path
from typing import Callable, NamedTuple, Sequence


class Subcommand(NamedTuple):
    """One row of the command table."""

    target: str  #: "module:function"
    summary: str  #: one line for --help


#: name -> Subcommand. Keep the summaries to one short line.
SUBCOMMANDS: dict[str, Subcommand] = {
    "demo": Subcommand("bihap_eval.demo:main",
                       "run the part of the closed loop that exists, record it, write a report"),
    "test": Subcommand("bihap_eval.cli:cmd_test",
                       "run the whole test suite (pytest over <pkg>/test and tests/); extra args go to pytest"),
    "setup": Subcommand("bihap_eval.cli:cmd_setup",
                        "create/update the environment and build the workspace [--rebuild] [--reinstall]"),
    "run": Subcommand("bihap_eval.cli:cmd_run",
                      "run PKG EXE [ARGS...] like `ros2 run` (ament index lookup), e.g. --ros-args -p k:=v"),
    "shell": Subcommand("bihap_eval.cli:cmd_shell", "an interactive shell with the environment active"),
    "python": Subcommand("bihap_eval.cli:cmd_python",
                         "the environment's Python with the workspace sourced (scripts, quick checks)"),
    "train": Subcommand("bihap_policy.train:main", "train the DDPG+HER policy"),
    "policy": Subcommand("bihap_policy.cli:main", "inspect and evaluate policy checkpoints"),
    "record": Subcommand("bihap_eval.record_cli:main", "record topics to an MCAP rosbag2"),
    "play": Subcommand("bihap_eval.play_cli:main", "replay a recorded bag"),
    "metrics": Subcommand("bihap_eval.metrics_cli:main", "compute metrics offline from a bag"),
    "experiment": Subcommand("bihap_eval.experiments:main", "run the paper's experiments over the ROS graph"),
    "report": Subcommand("bihap_eval.report:main", "write a report beside the paper's numbers"),
    "station": Subcommand("bihap_eval.station.cli:main",
                          "a person plays the game in a browser [--device none|emulated|serial://...]; prints the URL"),
}


class CliError(RuntimeError):
    """A user-facing error: printed as one line, exit code 2."""


def print_help(file=None) -> None:
    """Print the usage and the command table."""
    out = file or sys.stdout
    width = max(len(n) for n in SUBCOMMANDS)
    print("usage: ./bihap COMMAND [ARGS...]\n", file=out)
    print("Bi-Hap: bi-directional haptic in-hand telemanipulation on ROS 2 Jazzy.", file=out)
    print("The first run creates the environment in .bihap/ (a few minutes); later runs reuse it.\n",
          file=out)
    print("commands:", file=out)
    for name, sub in SUBCOMMANDS.items():
        print(f"  {name:<{width}}  {sub.summary}", file=out)
    print("\n`./bihap COMMAND --help` for a command's options.", file=out)


def load(target: str) -> Callable:
    """Import ``"module:function"``; CliError when it does not exist (yet)."""
    module_name, _, func_name = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        # only "this module is missing" means not implemented; a missing dependency
        # inside an existing module is a real error and must show its traceback
        missing = exc.name or ""
        if module_name == missing or module_name.startswith(missing + "."):
            raise CliError(f"not implemented yet ({module_name} does not exist)") from None
        raise
    func = getattr(module, func_name, None)
    if func is None:
        raise CliError(f"not implemented yet ({module_name} has no {func_name}())")
    return func


def call(func: Callable, prog: str, argv: list[str]) -> int:
    """Call a subcommand function with the convention of this module; return the exit code."""
    sys.argv = [prog, *argv]
    try:
        takes_args = bool(inspect.signature(func).parameters)
    except (TypeError, ValueError):
        takes_args = True
    result = func(argv) if takes_args else func()
    if result is None:
        return 0
    if isinstance(result, bool):
        return 0 if result else 1
    return int(result) if isinstance(result, int) else 0


def workspace_root() -> Path:
    """The repository root (``BIHAP_ROOT`` when set by ./bihap, else from this file)."""
    env = os.environ.get("BIHAP_ROOT")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / "bihap").is_file() and (parent / "requirements.lock").is_file():
            return parent
    return Path.cwd()


# ------------------------------------------------------------------ built-in commands
def resolve_executable(package: str, executable: str) -> Path:
    """``<prefix of PACKAGE>/lib/PACKAGE/EXECUTABLE``, exactly like ``ros2 run``.

    Raises CliError naming what is missing (package not in the ament index, or no
    such executable, listing the ones that exist).
    """
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix  # noqa: PLC0415

    try:
        prefix = Path(get_package_prefix(package))
    except PackageNotFoundError:
        raise CliError(f"package {package!r} not found in the ament index "
                       f"(AMENT_PREFIX_PATH={os.environ.get('AMENT_PREFIX_PATH', '')})") from None
    libdir = prefix / "lib" / package
    path = libdir / executable
    if path.is_file() and os.access(path, os.X_OK):
        return path
    found = sorted(p.name for p in libdir.iterdir()
                   if p.is_file() and os.access(p, os.X_OK)) if libdir.is_dir() else []
    raise CliError(f"no executable {executable!r} in package {package!r} "
                   f"(has: {', '.join(found) or 'none'})")


def cmd_run(argv: list[str]) -> int:
    """``bihap run PKG EXE [ARGS...]``: exec the executable (ARGS, --ros-args included)."""
    if len(argv) < 2 or argv[0] in ("-h", "--help"):
        print("usage: bihap run PACKAGE EXECUTABLE [ARGS...] [--ros-args ...]\n"
              "  e.g. ./bihap run bihap_eval reference_generator --ros-args -p waveform:=square")
        return 0 if argv[:1] in (["-h"], ["--help"]) else 2
    path = resolve_executable(argv[0], argv[1])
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


def cmd_test(argv: list[str]) -> int:
    """``bihap test [PYTEST ARGS...]``: the full suite; exit 0 when nothing was collected."""
    import pytest  # noqa: PLC0415

    root = workspace_root()
    args = list(argv)
    if not _has_path_arg(args):
        args += test_paths(root)
    args = ["-c", str(root / "pytest.ini"), "--rootdir", str(root), *args]
    rc = int(pytest.main(args))
    if rc == int(pytest.ExitCode.NO_TESTS_COLLECTED):
        print("bihap test: no tests were collected (pytest exit 5); treating as success")
        return 0
    return rc


def cmd_setup(argv: list[str]) -> int:
    """``bihap setup``: handled by tools/setup_env.py; from inside the env re-run it."""
    script = workspace_root() / "tools" / "setup_env.py"
    base = (workspace_root() / ".bihap" / "base_python")
    python = base.read_text().strip() if base.exists() else sys.executable
    os.execv(python, [python, str(script), "cli", "setup", *argv])
    return 0  # not reached


def cmd_shell(argv: list[str]) -> int:
    """``bihap shell``: an interactive shell (the environment is already active here)."""
    shell = os.environ.get("SHELL") or "/bin/bash"
    os.execvp(shell, [shell, *argv])
    return 0  # not reached


def cmd_python(argv: list[str]) -> int:
    """``bihap python ARGS...``: this environment's interpreter."""
    os.execv(sys.executable, [sys.executable, *argv])
    return 0  # not reached


def main(argv: list[str] | None = None) -> int:
    """Dispatch ``argv`` (without the program name) to a subcommand."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print_help()
        return 0
    name, rest = argv[0], argv[1:]
    sub = SUBCOMMANDS.get(name)
    if sub is None:
        print(f"bihap: unknown command {name!r}; `./bihap --help` lists them", file=sys.stderr)
        return 2
    try:
        return call(load(sub.target), f"bihap {name}", rest)
    except CliError as exc:
        print(f"bihap {name}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    # run the imported module's main, so that its classes (CliError) are the ones the
    # subcommand functions (loaded as bihap_eval.cli) raise
    from bihap_eval.cli import main as _main

    sys.exit(_main())
