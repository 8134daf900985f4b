#!/usr/bin/env python3
"""Create, check and enter the embedded Bi-Hap environment (no system ROS needed).

Run by ``./bihap`` with a plain Python 3.10-3.13 (standard library only). It keeps,
under ``<root>/.bihap/`` (gitignored, with a ``COLCON_IGNORE`` marker):

``venv/``
    a virtual environment with exactly the pins of ``requirements.lock``: the ROS 2
    Jazzy PyPI wheels (rclpy, common interfaces, rosidl generators, ament_cmake,
    colcon), MuJoCo, Gymnasium-Robotics, PyTorch, ... After the install, the wheels'
    exported CMake files, which name the wheel build machine's Python
    (``/opt/python/cp311-cp311/...``), are rewritten to this venv's paths so that
    ``rosidl_generate_interfaces`` can build ``bihap_msgs``.
``build/``, ``install/``, ``log/``
    ``colcon build --symlink-install --merge-install`` of the workspace (the
    repository root). With symlinks, editing a ``.py`` file needs no rebuild.
``venv.stamp``, ``build.stamp``
    hashes of what each step was made from. A step runs again only when its stamp
    changes, so a no-op ``./bihap ...`` costs a fraction of a second.

Commands (``python3 tools/setup_env.py COMMAND ...``)::

    ensure [--rebuild] [--reinstall]   make the environment current
    exec CMD [ARGS...]                 ensure, then exec CMD inside the environment
    cli [ARGS...]                      what ./bihap does: setup/python/shell handled
                                       here, every other command by the table of
                                       ``tools/commands.py`` (run with the venv's Python)
    env                                print the environment as shell ``export`` lines
"""
from __future__ import annotations

import contextlib
import fcntl
import glob
import hashlib
import importlib.util
import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Iterator, Sequence

#: Bump when this script changes how the venv is made (forces a fresh venv).
SETUP_VERSION = "1"

ROOT = Path(__file__).resolve().parent.parent
STATE = ROOT / ".bihap"
VENV = STATE / "venv"
BUILD = STATE / "build"
INSTALL = STATE / "install"
LOG = STATE / "log"
VENV_STAMP = STATE / "venv.stamp"
#: What sourcing install/setup.sh adds to the environment (captured after each build).
SOURCED_ENV = STATE / "sourced_env.json"
BUILD_STAMP = STATE / "build.stamp"
LOCK_FILE = ROOT / "requirements.lock"

#: The ROS wheels were built against this interpreter; their CMake exports name it.
WHEEL_PYTHON_PREFIX = "/opt/python/cp311-cp311"

#: Files of a package whose *content* decides whether colcon must run again.
BUILD_INPUT_FILES = ("package.xml", "setup.py", "setup.cfg", "CMakeLists.txt")
#: Interface definition folders (content hashed).
INTERFACE_DIRS = ("msg", "srv", "action")
#: Folders whose *file list* matters (content is symlinked into share/; bihap_msgs installs the
#: bihap_common Python package file by file, so a new module there needs a colcon run too).
LISTED_DIRS = ("config", "launch", "resource", "station", "bihap_common")

IN_HELP = ("-h", "--help", "help")


class SetupError(RuntimeError):
    """A setup step failed; the message says what to do."""


def say(msg: str) -> None:
    """Print a progress line of the setup to stderr (stdout stays for the command)."""
    print(f"[bihap] {msg}", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- stamps
def venv_stamp() -> str:
    """Hash of what the venv is made from: the lock file, this script's version, Python."""
    h = hashlib.sha256()
    h.update(SETUP_VERSION.encode())
    h.update(f"{sys.version_info.major}.{sys.version_info.minor}".encode())
    h.update(LOCK_FILE.read_bytes() if LOCK_FILE.exists() else b"")
    return h.hexdigest()


def workspace_packages() -> list[Path]:
    """Package folders of the workspace: top-level folders holding a package.xml."""
    return sorted(p.parent for p in ROOT.glob("*/package.xml")
                  if not (p.parent / "COLCON_IGNORE").exists())


def build_stamp() -> str:
    """Hash of every input that needs a colcon run when it changes.

    Hashed by content: package.xml, setup.py, setup.cfg, CMakeLists.txt and the
    msg/srv/action files of each package, colcon.meta. Hashed by name only: the files
    under config/, launch/, resource/ and station/ (symlink-install links their content).
    Python sources are not inputs: the develop install points at the source tree.
    """
    h = hashlib.sha256()
    h.update(venv_stamp().encode())
    meta = ROOT / "colcon.meta"
    if meta.exists():
        h.update(meta.read_bytes())
    for pkg in workspace_packages():
        h.update(f"pkg:{pkg.name}\0".encode())
        for name in BUILD_INPUT_FILES:
            f = pkg / name
            if f.exists():
                h.update(f"file:{name}\0".encode() + f.read_bytes())
        for d in INTERFACE_DIRS:
            for f in sorted((pkg / d).glob("*")):
                if f.is_file():
                    h.update(f"iface:{d}/{f.name}\0".encode() + f.read_bytes())
        for d in LISTED_DIRS:
            base = pkg / d
            if base.is_dir():
                for f in sorted(base.rglob("*")):
                    if f.is_file() and "__pycache__" not in f.parts:
                        h.update(f"list:{f.relative_to(pkg)}\0".encode())
    return h.hexdigest()


def read_stamp(path: Path) -> str:
    """The stored stamp, or '' when there is none."""
    try:
        return path.read_text().strip()
    except OSError:
        return ""


# ---------------------------------------------------------------------- environment
def venv_python() -> Path:
    """The venv's interpreter."""
    return VENV / "bin" / "python"


def site_packages(prefix: Path) -> Path:
    """``<prefix>/lib/pythonX.Y/site-packages`` for the running Python version."""
    return prefix / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"


def _join(*parts: str | os.PathLike | None) -> str:
    """Join path-list entries, dropping empties and duplicates (first wins)."""
    seen: list[str] = []
    for part in parts:
        if not part:
            continue
        for p in str(part).split(os.pathsep):
            if p and p not in seen:
                seen.append(p)
    return os.pathsep.join(seen)


def workspace_env(base: dict[str, str] | None = None, *, sourced: bool = True) -> dict[str, str]:
    """The process environment with the venv active and the workspace sourced.

    Equivalent to activating the venv and sourcing ``.bihap/install/setup.sh``, plus
    what ``ros_wheels_bootstrapper`` would do on every interpreter start (library
    path of the wheels), done once here so node processes start directly.
    """
    env = dict(os.environ if base is None else base)
    sp = site_packages(VENV)
    wheel_libs = sorted(glob.glob(str(sp / "ros_*.libs")))
    env["VIRTUAL_ENV"] = str(VENV)
    env.pop("PYTHONHOME", None)
    env["PATH"] = _join(VENV / "bin", INSTALL / "bin", env.get("PATH", "/usr/bin:/bin"))
    env["PYTHONPATH"] = _join(site_packages(INSTALL), env.get("PYTHONPATH"))
    env["LD_LIBRARY_PATH"] = _join(INSTALL / "lib", VENV / "lib", *wheel_libs,
                                   env.get("LD_LIBRARY_PATH"))
    env["_ROS_WHEELS_BOOTSTRAP_COMPLETE"] = "1"
    env["AMENT_PREFIX_PATH"] = _join(INSTALL, VENV, env.get("AMENT_PREFIX_PATH"))
    env["CMAKE_PREFIX_PATH"] = _join(INSTALL, VENV, env.get("CMAKE_PREFIX_PATH"))
    env["COLCON_PREFIX_PATH"] = _join(INSTALL, env.get("COLCON_PREFIX_PATH"))
    env.setdefault("ROS_DISTRO", "jazzy")
    env.setdefault("ROS_VERSION", "2")
    env.setdefault("ROS_PYTHON_VERSION", "3")
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    if not env.get("DISPLAY"):
        # headless MuJoCo rendering (Debian's libosmesa6)
        env.setdefault("MUJOCO_GL", "osmesa")
        env.setdefault("PYOPENGL_PLATFORM", "osmesa")
    env["BIHAP_ROOT"] = str(ROOT)
    env["BIHAP_ENV"] = "embedded"
    if sourced:
        try:
            added: dict[str, list[str]] = json.loads(SOURCED_ENV.read_text())
        except (OSError, ValueError):
            added = {}
        for key, entries in added.items():
            env[key] = _join(*entries, env.get(key))
    return env


def capture_sourced_env() -> None:
    """Record what ``. .bihap/install/setup.sh`` adds (colcon's hooks: PYTHONPATH of the
    develop-installed packages, AMENT_PREFIX_PATH, ...), so that entering the
    environment later needs no shell and no extra Python start."""
    base = workspace_env(sourced=False)
    out = subprocess.run(["sh", "-c", '. "$1/setup.sh" >/dev/null && env -0', "sh", str(INSTALL)],
                         env=base, capture_output=True, check=True).stdout
    after = dict(item.split("=", 1) for item in out.decode().split("\0") if "=" in item)
    added: dict[str, list[str]] = {}
    for key, value in after.items():
        if key.startswith("_") or key in ("PWD", "SHLVL", "OLDPWD"):
            continue
        old = base.get(key, "")
        if value == old:
            continue
        old_parts = set(old.split(os.pathsep)) if old else set()
        new_parts = [p for p in value.split(os.pathsep) if p and p not in old_parts]
        if new_parts:
            added[key] = new_parts
    SOURCED_ENV.write_text(json.dumps(added, indent=1, sort_keys=True) + "\n")


# -------------------------------------------------------------------------- steps
def run(cmd: Sequence[str | os.PathLike], *, env: dict[str, str] | None = None,
        quiet_log: Path | None = None, cwd: Path = ROOT) -> None:
    """Run a setup command; on failure raise SetupError with its output's tail.

    Without ``quiet_log`` its output goes to stderr (stdout is the subcommand's).
    """
    printable = " ".join(shlex.quote(str(c)) for c in cmd)
    if quiet_log is None:
        rc = subprocess.call([str(c) for c in cmd], env=env, cwd=cwd, stdout=sys.stderr)
        if rc != 0:
            raise SetupError(f"command failed ({rc}): {printable}")
        return
    quiet_log.parent.mkdir(parents=True, exist_ok=True)
    with open(quiet_log, "w") as log:
        rc = subprocess.call([str(c) for c in cmd], env=env, cwd=cwd,
                             stdout=log, stderr=subprocess.STDOUT)
    if rc != 0:
        tail = quiet_log.read_text(errors="replace").splitlines()[-40:]
        raise SetupError(f"command failed ({rc}): {printable}\n  (full log: {quiet_log})\n"
                         + "\n".join("    " + line for line in tail))


def fix_wheel_cmake_paths() -> int:
    """Point the ROS wheels' CMake exports and prefix files at this venv.

    The wheels were built in manylinux with ``/opt/python/cp311-cp311``; e.g.
    ``share/std_msgs/cmake/export_std_msgs__rosidl_generator_pyExport.cmake`` lists
    its Python include and NumPy include dirs there. Returns the number of files fixed.
    """
    import sysconfig  # noqa: PLC0415 - only needed here

    # the venv's C headers are its base interpreter's, i.e. this interpreter's
    include = sysconfig.get_paths()["include"]
    pyver = f"python{sys.version_info.major}.{sys.version_info.minor}"
    replacements = [
        (f"{WHEEL_PYTHON_PREFIX}/include/python3.11", include),
        (f"{WHEEL_PYTHON_PREFIX}/lib/python3.11/site-packages", str(site_packages(VENV))),
        (f"{WHEEL_PYTHON_PREFIX}/lib/{pyver}/site-packages", str(site_packages(VENV))),
        (WHEEL_PYTHON_PREFIX, str(VENV)),
    ]
    fixed = 0
    for path in (VENV / "share").rglob("*"):
        if not path.is_file() or path.is_symlink():
            continue
        try:
            text = path.read_text()
        except (UnicodeDecodeError, OSError):
            continue
        if WHEEL_PYTHON_PREFIX not in text:
            continue
        for old, new in replacements:
            text = text.replace(old, new)
        path.write_text(text)
        fixed += 1
    return fixed


#: Debian packages that setup installs with apt-get when it runs as root and they are missing:
#: (package, glob patterns of a file that shows it is installed, what it is for).
DEBIAN_PACKAGES: tuple[tuple[str, tuple[str, ...], str], ...] = (
    ("libosmesa6", ("/usr/lib/*/libOSMesa.so*", "/usr/lib/libOSMesa.so*"), "headless MuJoCo pictures"),
    ("chromium", ("/usr/bin/chromium",), "the operator station's browser test (headless)"),
    ("chromium-driver", ("/usr/bin/chromedriver",), "Selenium's driver for that chromium"),
)


def missing_debian_packages() -> list[tuple[str, str]]:
    """``(package, why)`` of :data:`DEBIAN_PACKAGES` whose marker files are absent."""
    return [(name, why) for name, patterns, why in DEBIAN_PACKAGES
            if not any(glob.glob(pat) for pat in patterns)]


def ensure_debian_packages() -> None:
    """Install the missing :data:`DEBIAN_PACKAGES` with one apt-get run (root only; else say how)."""
    missing = missing_debian_packages()
    if not missing:
        return
    names = [name for name, _ in missing]
    what = "; ".join(f"{name}: {why}" for name, why in missing)
    if os.geteuid() != 0 or not shutil.which("apt-get"):
        say(f"not installed ({what}); install with: sudo apt-get install {' '.join(names)}")
        return
    say(f"installing {' '.join(names)} with apt-get ({what}) ...")
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    ok = subprocess.call(["apt-get", "update", "-qq"], env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) == 0
    ok = ok and subprocess.call(["apt-get", "install", "-y", "-qq", "--no-install-recommends", *names],
                                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) == 0
    if not ok:
        say(f"could not install {' '.join(names)} with apt-get; continuing without them ({what})")


def make_venv() -> None:
    """Create the venv from requirements.lock and fix up the ROS wheels' CMake paths."""
    if not LOCK_FILE.exists():
        raise SetupError(f"{LOCK_FILE.name} is missing: it lists the exact package versions")
    t0 = time.monotonic()
    for d in (VENV, BUILD, INSTALL):
        shutil.rmtree(d, ignore_errors=True)
    BUILD_STAMP.unlink(missing_ok=True)
    VENV_STAMP.unlink(missing_ok=True)
    say(f"creating the Python environment in {VENV.relative_to(ROOT)} "
        f"(Python {sys.version.split()[0]}, {LOCK_FILE.name}) - a few minutes, once ...")
    run([sys.executable, "-m", "venv", VENV], quiet_log=STATE / "venv.log")
    (STATE / "base_python").write_text(sys.executable + "\n")  # ./bihap's fast path
    n_pins = sum(1 for line in LOCK_FILE.read_text().splitlines()
                 if line.strip() and not line.startswith("#"))
    say(f"installing {n_pins} pinned packages with pip (log: .bihap/pip.log) ...")
    pip_env = {**os.environ, "PIP_DISABLE_PIP_VERSION_CHECK": "1", "_ROS_WHEELS_BOOTSTRAP_COMPLETE": "1"}
    # --no-deps: the lock file is the complete, solved set; nothing unpinned comes in
    # (in particular never another torch). `pip check` below proves it is complete.
    run([venv_python(), "-m", "pip", "install", "--no-deps", "--progress-bar", "off",
         "-r", LOCK_FILE], env=pip_env, quiet_log=STATE / "pip.log")
    check = subprocess.run([str(venv_python()), "-m", "pip", "check"], env=pip_env,
                           capture_output=True, text=True)
    if check.returncode != 0:
        raise SetupError("requirements.lock is not a complete set of packages "
                         "(regenerate it with tools/lock.py):\n" + check.stdout + check.stderr)
    fixed = fix_wheel_cmake_paths()
    ensure_debian_packages()
    VENV_STAMP.write_text(venv_stamp() + "\n")
    say(f"environment ready in {time.monotonic() - t0:.0f} s ({fixed} ROS CMake files re-pointed)")


def colcon_build() -> None:
    """``colcon build`` of the workspace into .bihap/ (symlink, merged install)."""
    t0 = time.monotonic()
    say("building the workspace (colcon build) ...")
    env = workspace_env(sourced=False)
    env["MAKEFLAGS"] = env.get("MAKEFLAGS", f"-j{os.cpu_count() or 2}")
    cmd = [VENV / "bin" / "colcon", "--log-base", LOG, "build",
           "--symlink-install", "--merge-install",
           "--build-base", BUILD, "--install-base", INSTALL,
           "--cmake-args", "-DBUILD_TESTING=OFF", f"-DPython3_EXECUTABLE={venv_python()}",
           "-DCMAKE_BUILD_TYPE=Release"]
    run(cmd, env=env)
    capture_sourced_env()
    BUILD_STAMP.write_text(build_stamp() + "\n")
    say(f"workspace built in {time.monotonic() - t0:.0f} s")


@contextlib.contextmanager
def setup_lock() -> Iterator[None]:
    """Serialise setups of this checkout (several shells may run ./bihap at once)."""
    STATE.mkdir(exist_ok=True)
    (STATE / "COLCON_IGNORE").touch()
    with open(STATE / "setup.lock", "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def is_current() -> bool:
    """True when neither the venv nor the workspace build is stale."""
    return (venv_python().exists() and SOURCED_ENV.exists()
            and read_stamp(VENV_STAMP) == venv_stamp()
            and read_stamp(BUILD_STAMP) == build_stamp())


def ensure(*, reinstall: bool = False, rebuild: bool = False) -> None:
    """Make the venv and the workspace build current (cheap when nothing changed)."""
    if not (reinstall or rebuild) and is_current():
        return
    with setup_lock():
        if reinstall or not venv_python().exists() or read_stamp(VENV_STAMP) != venv_stamp():
            make_venv()
        if rebuild or read_stamp(BUILD_STAMP) != build_stamp():
            colcon_build()


# ---------------------------------------------------------------------------- main
def exec_in_env(argv: Sequence[str | os.PathLike]) -> None:
    """Replace this process with ``argv`` inside the environment (signals go to it)."""
    env = workspace_env()
    exe = shutil.which(str(argv[0]), path=env["PATH"]) or str(argv[0])
    os.execve(exe, [str(a) for a in argv], env)


def print_help() -> int:
    """Print ./bihap's help without needing the environment (the CLI is plain Python)."""
    spec = importlib.util.spec_from_file_location(
        "_bihap_commands", ROOT / "tools" / "commands.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    try:
        module.print_help()
    except BrokenPipeError:  # e.g. ./bihap --help | head
        pass
    return 0


def cmd_setup(args: list[str]) -> int:
    """``./bihap setup [--rebuild] [--reinstall]``: create/update the environment only."""
    unknown = [a for a in args if a not in ("--rebuild", "--reinstall")]
    if unknown or any(a in IN_HELP for a in args):
        print("usage: bihap setup [--rebuild] [--reinstall]\n"
              "  create the venv and build the workspace when missing or stale\n"
              "  --rebuild    run colcon build again\n"
              "  --reinstall  recreate the venv from requirements.lock (and rebuild)")
        return 0 if not unknown else 2
    was_current = is_current()
    t0 = time.monotonic()
    ensure(reinstall="--reinstall" in args, rebuild="--rebuild" in args)
    state = "was already up to date" if was_current and not args else "is up to date"
    say(f"environment {state} ({time.monotonic() - t0:.1f} s): venv {VENV.relative_to(ROOT)}, "
        f"workspace {INSTALL.relative_to(ROOT)}")
    return 0


def main(argv: list[str]) -> int:
    """Entry point; see the module docstring."""
    if not argv:
        argv = ["cli"]
    command, args = argv[0], argv[1:]
    try:
        if command == "ensure":
            ensure(reinstall="--reinstall" in args, rebuild="--rebuild" in args)
            return 0
        if command == "env":
            ensure()
            for key, value in sorted(workspace_env().items()):
                if os.environ.get(key) != value:
                    print(f"export {key}={shlex.quote(value)}")
            return 0
        if command == "exec":
            if not args:
                raise SetupError("usage: setup_env.py exec CMD [ARGS...]")
            ensure()
            exec_in_env(args)
        if command == "cli":
            if not args or args[0] in IN_HELP:
                return print_help()
            sub, rest = args[0], args[1:]
            if sub == "setup":
                return cmd_setup(rest)
            ensure()
            if sub == "python":
                exec_in_env([venv_python(), *rest])
            if sub == "shell":
                shell = os.environ.get("SHELL") or "/bin/bash"
                if Path(shell).name == "bash":
                    rc = STATE / "shellrc"
                    # ~/.bashrc may put other Pythons first (pyenv, conda): the venv goes first again
                    rc.write_text('[ -f ~/.bashrc ] && . ~/.bashrc\n'
                                  f'export PATH={shlex.quote(str(VENV / "bin"))}:"$PATH"\n'
                                  'PS1="(bihap) $PS1"\n')
                    exec_in_env([shell, "--rcfile", rc, "-i", *rest])
                exec_in_env([shell, *rest])
            exec_in_env([venv_python(), ROOT / "tools" / "commands.py", *args])
        raise SetupError(f"unknown command {command!r} (ensure, exec, cli, env)")
    except SetupError as exc:
        say(f"setup failed: {exc}")
        return 1
    except KeyboardInterrupt:
        say("interrupted")
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
