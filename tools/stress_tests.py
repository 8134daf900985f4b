#!/usr/bin/env python3
"""Stress check of the test suite: the whole suite K times in a row on a loaded machine.

    ./bihap python tools/stress_tests.py --runs K [--load-cores N] [--out FILE] [-- PYTEST ARGS...]

A test that passes on an idle machine but fails now and then on a busy one (a discovery
race, a fixed sleep, a latency bound) fails CI for everyone. This runs ``./bihap test``
(the CI invocation: pytest with pytest.ini over every ``<pkg>/test`` and ``tests/``; the
arguments after ``--`` are passed on, e.g. ``-- -k "sim_node or reference"``) ``K`` times
while ``N`` CPU cores are kept busy (``stress-ng --cpu N`` when installed, else one Python
spinner process per core). Per run it prints the wall time, the passed/failed counts
and every failing test id; it writes a JSON summary (default ``out/stress/summary.json``,
rewritten after each run, with each run's pytest log and JUnit XML next to it) and exits
1 if any run failed (130 when interrupted). The load is stopped on every exit, Ctrl-C
included; a spinner also ends by itself when this script dies.

Not part of the test suite (it runs the suite); the lead runs it before resolving
test-related work and after any change to tests/harness.py. Standard library only.
"""
from __future__ import annotations

import argparse
import ctypes
import datetime as _dt
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_OUT = ROOT / "out" / "stress" / "summary.json"

#: a busy loop that ends once its parent (this script) is gone, even after a SIGKILL
SPINNER = ("import os\n"
           "parent = os.getppid()\n"
           "while os.getppid() == parent:\n"
           "    for _ in range(1_000_000):\n"
           "        pass\n")

#: pytest's short test summary lines (-rf / -ra): "FAILED tests/x.py::test_y - reason"
SUMMARY_RX = re.compile(r"^(FAILED|ERROR) (\S+)")
#: pytest's final line, e.g. "== 3 failed, 120 passed, 2 skipped in 300.12s =="
COUNT_RX = re.compile(r"(\d+) (passed|failed|errors?|skipped|xfailed|xpassed|deselected)")


def _die_with_parent() -> None:
    """preexec_fn: the child gets SIGKILL when this process dies (Linux prctl; else nothing)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


class Load:
    """``cores`` busy CPU cores until :meth:`stop`."""

    def __init__(self, cores: int) -> None:
        self.cores = cores
        self.procs: list[subprocess.Popen] = []
        self.tool = "none"

    def start(self) -> None:
        if self.cores <= 0:
            return
        stress_ng = shutil.which("stress-ng")
        common = dict(stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                      start_new_session=True, preexec_fn=_die_with_parent)
        if stress_ng:
            self.tool = f"stress-ng --cpu {self.cores}"
            self.procs.append(subprocess.Popen([stress_ng, "--cpu", str(self.cores), "--quiet"], **common))
        else:
            self.tool = f"{self.cores} python spinner(s)"
            for _ in range(self.cores):
                self.procs.append(subprocess.Popen([sys.executable, "-c", SPINNER], **common))

    def stop(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)  # its own session: stress-ng's workers too
                except ProcessLookupError:
                    pass
        for p in self.procs:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait()
        self.procs.clear()


def parse_junit(path: Path) -> dict:
    """Counts and failing test ids from pytest's JUnit XML (empty when it is missing)."""
    out = {"tests": 0, "failed": 0, "errors": 0, "skipped": 0, "failing": []}
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError):
        return out
    for case in root.iter("testcase"):
        out["tests"] += 1
        kinds = {child.tag for child in case}
        if "failure" in kinds:
            out["failed"] += 1
        elif "error" in kinds:
            out["errors"] += 1
        elif "skipped" in kinds:
            out["skipped"] += 1
        if kinds & {"failure", "error"}:
            # classname "tests.test_sim_node" (+ ".Class") -> a readable id; the summary lines
            # of the log give the exact node id, this is the fallback
            out["failing"].append(f"{case.get('classname', '')}::{case.get('name', '')}")
    return out


def parse_log(text: str) -> tuple[list[str], dict[str, int]]:
    """Failing node ids (short summary) and the final counts line of a pytest log."""
    failing = []
    for line in text.splitlines():
        m = SUMMARY_RX.match(line)
        if m and m.group(2) not in failing:
            failing.append(m.group(2))
    counts: dict[str, int] = {}
    tail = [ln for ln in text.splitlines() if " in " in ln and COUNT_RX.search(ln)]
    if tail:
        for n, kind in COUNT_RX.findall(tail[-1]):
            counts["errors" if kind.startswith("error") else kind] = int(n)
    return failing, counts


def run_suite(k: int, out_dir: Path, pytest_args: list[str], show_output: bool) -> dict:
    """One ``./bihap test`` run; its result record."""
    log_path = out_dir / f"run_{k:02d}.log"
    xml_path = out_dir / f"run_{k:02d}.junit.xml"
    xml_path.unlink(missing_ok=True)
    cmd = [str(ROOT / "bihap"), "test", "-ra", f"--junitxml={xml_path}", *pytest_args]
    t0 = time.monotonic()
    with open(log_path, "w") as log:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, text=True, errors="replace")
        try:
            assert proc.stdout is not None
            for line in proc.stdout:
                log.write(line)
                if show_output:
                    sys.stdout.write(line)
            rc = proc.wait()
        except BaseException:
            # Ctrl-C in a terminal reaches pytest too (same process group), which then stops its
            # node processes; a signal to this script alone is passed on. Never a second SIGINT
            # to a pytest in its teardown: that could orphan the nodes it is stopping.
            for sig, wait_s in ((None, 2.0), (signal.SIGINT, 60.0), (signal.SIGKILL, 10.0)):
                if sig is not None:
                    proc.send_signal(sig)
                try:
                    proc.wait(timeout=wait_s)
                    break
                except subprocess.TimeoutExpired:
                    continue
            raise
    wall = time.monotonic() - t0
    junit = parse_junit(xml_path)
    failing, counts = parse_log(log_path.read_text(errors="replace"))
    if not failing:
        failing = junit["failing"]
    failed = counts.get("failed", junit["failed"])
    errors = counts.get("errors", junit["errors"])
    passed = counts.get("passed", junit["tests"] - junit["failed"] - junit["errors"] - junit["skipped"])
    return {"run": k, "rc": rc, "ok": rc == 0, "wall_s": round(wall, 1), "passed": passed,
            "failed": failed, "errors": errors, "skipped": counts.get("skipped", junit["skipped"]),
            "failing": failing, "log": str(log_path), "junit": str(xml_path)}


def write_summary(path: Path, summary: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(summary, indent=2) + "\n")
    tmp.replace(path)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    pytest_args: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, pytest_args = argv[:i], argv[i + 1:]
    ap = argparse.ArgumentParser(
        prog="./bihap python tools/stress_tests.py",
        description="Run the whole test suite (./bihap test) K times in a row while N CPU cores\n"
                    "are kept busy; report every failing test id per run. Arguments after '--'\n"
                    "go to pytest. Not part of the suite: run it before resolving test-related\n"
                    "work and after any change to tests/harness.py.",
        epilog="examples:\n"
               "  ./bihap python tools/stress_tests.py --runs 5\n"
               "  ./bihap python tools/stress_tests.py --runs 1 -- -k \"sim_node or reference\"\n"
               "exit status: 0 every run passed, 1 a run failed, 130 interrupted",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=5, metavar="K", help="suite runs in a row (default 5)")
    ap.add_argument("--load-cores", type=int, default=1, metavar="N",
                    help="CPU cores kept busy meanwhile (default 1; 0: no load)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, metavar="FILE",
                    help=f"JSON summary (default {DEFAULT_OUT.relative_to(ROOT)}); run logs and JUnit XML "
                         "go next to it")
    ap.add_argument("--stop-on-fail", action="store_true", help="stop after the first failing run")
    ap.add_argument("--show-output", action="store_true", help="stream pytest's output (else only to the logs)")
    args = ap.parse_args(argv)
    if args.runs < 1 or args.load_cores < 0:
        ap.error("--runs must be >= 1 and --load-cores >= 0")

    out = args.out if args.out.is_absolute() else Path.cwd() / args.out
    out_dir = out.parent
    out_dir.mkdir(parents=True, exist_ok=True)
    load = Load(args.load_cores)
    summary = {"started": _dt.datetime.now().isoformat(timespec="seconds"), "runs_requested": args.runs,
               "load_cores": args.load_cores, "load": "none", "cpu_count": os.cpu_count(),
               "command": ["./bihap", "test", "-ra", "--junitxml=...", *pytest_args],
               "runs": [], "all_passed": False, "interrupted": False, "failing_tests": {}}

    def on_term(signum, _frame):  # SIGTERM/SIGHUP: the same clean-up as Ctrl-C
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGHUP, on_term)
    rc = 0
    try:
        load.start()
        summary["load"] = load.tool
        print(f"[stress] {args.runs} run(s) of ./bihap test {' '.join(pytest_args)}".rstrip()
              + f"; load: {load.tool} on {os.cpu_count()} core(s); summary: {out}", flush=True)
        for k in range(1, args.runs + 1):
            print(f"[stress] run {k}/{args.runs} ...", flush=True)
            r = run_suite(k, out_dir, pytest_args, args.show_output)
            summary["runs"].append(r)
            for test_id in r["failing"]:
                summary["failing_tests"][test_id] = summary["failing_tests"].get(test_id, 0) + 1
            state = "ok" if r["ok"] else f"FAILED (rc {r['rc']})"
            print(f"[stress] run {k}/{args.runs}: {state} in {r['wall_s']:.0f} s: {r['passed']} passed, "
                  f"{r['failed']} failed, {r['errors']} errors, {r['skipped']} skipped  (log: {r['log']})",
                  flush=True)
            for test_id in r["failing"]:
                print(f"[stress]     FAILED {test_id}", flush=True)
            write_summary(out, summary)
            if not r["ok"]:
                rc = 1
                if args.stop_on_fail:
                    break
    except KeyboardInterrupt:
        summary["interrupted"] = True
        rc = 130
        print("\n[stress] interrupted", flush=True)
    finally:
        load.stop()
        summary["finished"] = _dt.datetime.now().isoformat(timespec="seconds")
        summary["all_passed"] = rc == 0 and len(summary["runs"]) == args.runs
        write_summary(out, summary)
    bad = sum(not r["ok"] for r in summary["runs"])
    print(f"[stress] {len(summary['runs']) - bad}/{len(summary['runs'])} run(s) passed; summary: {out}")
    for test_id, n in sorted(summary["failing_tests"].items(), key=lambda kv: (-kv[1], kv[0])):
        print(f"[stress]   {test_id}: failed in {n}/{len(summary['runs'])} run(s)")
    return rc


if __name__ == "__main__":
    sys.exit(main())
