"""Training run directories at a glance: what each run is, how far it got, whether it must go on.

Training here spans days and sessions; ``./bihap policy runs`` answers "what is running, what must
be resumed, and with which command" from the files every run directory holds (no process of the
run needs to be alive):

* ``config.json`` (the learner, its seed, a warm start's source), ``metrics.csv`` (periodic
  evaluations), ``state.json`` (a library learner's counters) or ``last.pt`` (ours);
* ``STATUS.md``, whose ``**State: ...**`` sentence says whether the run must continue;
* ``/proc/*/cmdline``: a process whose arguments name the run directory (``--run-dir``) is
  running on it now (a trainer, or any script that takes the option).

Env steps are the run's own; ``total_env_steps`` adds a warm start's source
(:func:`bihap_policy.plots.warm_start_offset`), the axis the learner comparison uses.
"""
from __future__ import annotations

import csv
import json
import os
import re
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from bihap_policy.checkpoint import read_sessions
from bihap_policy.plots import source_in_all, warm_start_offset

#: Reward types that change the learner's name (the upstream runs' sparse one does not).
REWARD_NAMES = {"tiered": "tiered reward", "sparse_bonus": "precision bonus", "paper": "paper's Eq. 4 reward"}
#: Where ``./bihap train`` and ``train_sb3.py`` runs live (relative to the repository root).
DEFAULT_ROOT = Path("bihap_policy/runs")


def is_library(config: dict[str, Any]) -> bool:
    """Whether a run's ``config.json`` is ``train_sb3.py``'s (it names its algorithm; ours is a TrainConfig)."""
    return "algo" in config


def learner_name(run: Path, config: dict[str, Any] | None = None, offset: int | None = None) -> str:
    """The learner of ``run`` in words: the library learner's own name, or our trainer's with the
    changes its config makes (inputs, replay, reward, warm start). ``config`` / ``offset``: the
    run's ``config.json`` and :func:`warm_start_offset` env steps, when the caller has them."""
    config = config if config is not None else json.loads((Path(run) / "config.json").read_text())
    if config.get("learner") or is_library(config):  # train_sb3.py names its learner
        return config.get("learner") or str(config["algo"])
    changes = [f"Next-Future {config['next_share']:g}" if config.get("next_share") else "",
               "goal-relative quaternion" if config.get("relative_quat") else "",
               f"drop penalty {config['drop_penalty']:g}" if config.get("drop_penalty") else "",
               REWARD_NAMES.get(config.get("reward_type"), "")]
    steps0 = offset if offset is not None else warm_start_offset(Path(run))[0]
    init = config.get("extra", {}).get("init_from") or {}
    if steps0:
        changes.append(f"warm start at {steps0:,}")
    elif init.get("env_steps"):  # a warm start from another task: a new curve, its source named
        changes.append(f"warm start from {init.get('source_env_id', 'another task')} at "
                       f"{source_in_all(init)[0]:,}")
    return " + ".join(["bihap_policy DDPG+HER", *filter(None, changes)])


@dataclass
class RunSummary:
    """One run directory. Rates are periodic-block success at the last step (0.1 / 0.05 rad)."""

    name: str
    learner: str
    seed: int | None
    env_id: str
    library: bool
    env_steps: int
    steps_from: str
    """Where ``env_steps`` comes from: ``state.json``, ``last.pt`` or, without a checkpoint,
    ``last evaluation`` (a lower bound)."""
    total_env_steps: int
    evaluations: int
    last_eval: dict[str, float] | None
    best_005: dict[str, float] | None
    state: str
    training_now: list[int]
    resume: str
    """The command that resumes it: the budget of its last start (``sessions.log``), ``N`` where
    that start did not record one (our trainer's runs before session 20: see ``STATUS.md``)."""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def status_state(run: Path) -> str:
    """The ``**State: ...**`` phrase of ``run/STATUS.md`` (up to its first period, parenthesis or
    the closing ``**``; at most 60 characters), or "no STATUS.md"."""
    path = Path(run) / "STATUS.md"
    if not path.is_file():
        return "no STATUS.md"
    m = re.search(r"\*\*State:\s*([^*]*)", path.read_text())
    if not m:
        return "STATUS.md without a State line"
    phrase = re.split(r"[.(]", " ".join(m.group(1).split()), maxsplit=1)[0].strip().rstrip(",;:")
    return phrase[:60] or "?"


def training_processes(proc_root: Path = Path("/proc")) -> dict[str, list[int]]:
    """``{run dir: [pids]}`` of processes with ``--run-dir DIR`` among their arguments (Linux
    ``/proc``; empty where it cannot be read). A relative ``DIR`` is resolved against the
    process's own working directory where that can be read, else kept as given."""
    out: dict[str, list[int]] = {}
    try:
        entries = list(Path(proc_root).iterdir())
    except OSError:
        return out
    for entry in entries:
        if not entry.name.isdigit():
            continue
        try:
            args = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        for i, a in enumerate(args):
            if a == b"--run-dir" and i + 1 < len(args):
                value = args[i + 1]
            elif a.startswith(b"--run-dir="):
                value = a[len(b"--run-dir="):]
            else:
                continue
            if not value.strip(b"/"):
                continue
            run = Path(value.decode(errors="replace").rstrip("/"))
            if not run.is_absolute():
                try:
                    run = Path(os.readlink(entry / "cwd")) / run
                except OSError:
                    pass
            out.setdefault(str(run), []).append(int(entry.name))
    return out


def _own_env_steps(run: Path, rows: list[dict[str, str]]) -> tuple[int, str]:
    """``(env steps, where from)``: a library learner's ``state.json``, ours' ``last.pt``
    counters, else the last evaluation (a lower bound: the run may have gone on after it)."""
    state = run / "state.json"
    if state.is_file():
        return int(json.loads(state.read_text()).get("env_steps", 0)), "state.json"
    last = run / "last.pt"
    if last.is_file():
        import torch  # noqa: PLC0415 - lazy: torch is slow to import

        d = torch.load(last, map_location="cpu", weights_only=False)
        return int(d.get("counters", {}).get("env_steps", 0)), "last.pt"
    return (int(float(rows[-1]["env_steps"])) if rows else 0), "last evaluation"


def resume_command(run: Path, config: dict[str, Any], own_steps: int) -> str:
    """The command that resumes ``run``, with the budget of its last start (``sessions.log``);
    ``N`` where that start recorded none or the run has reached it (choose the new budget)."""
    budget = next((x["total_steps"] for x in reversed(read_sessions(run)) if "total_steps" in x), None)
    steps = f" --total-steps {budget}" if budget is not None and own_steps < budget else " --total-steps N"
    if is_library(config):
        return f"./bihap python bihap_policy/scripts/train_sb3.py --run-dir {run} --algo {config['algo']}{steps}"
    return f"./bihap train --run-dir {run}{steps}"


def summarize(run: Path, processes: dict[str, list[int]] | None = None) -> RunSummary:
    """The :class:`RunSummary` of the run directory ``run`` (``processes``: :func:`training_processes`)."""
    run = Path(run)
    config = json.loads((run / "config.json").read_text())
    metrics = run / "metrics.csv"
    rows = list(csv.DictReader(metrics.open())) if metrics.is_file() else []
    steps0, _ = warm_start_offset(run)

    def point(r: dict[str, str]) -> dict[str, float]:
        return {"env_steps": steps0 + int(float(r["env_steps"])), "success_0.1": float(r["success_rate_0.1"]),
                "success_0.05": float(r["success_rate_0.05"])}

    best = max(rows, key=lambda r: float(r["success_rate_0.05"])) if rows else None
    own, steps_from = _own_env_steps(run, rows)
    pids = sorted(pid for d, ps in (processes or {}).items() for pid in ps
                  if Path(d).resolve() == run.resolve())
    return RunSummary(name=run.name, learner=learner_name(run, config, steps0), seed=config.get("seed"),
                      env_id=str(config.get("env_id", "?")), library=is_library(config), env_steps=own,
                      steps_from=steps_from, total_env_steps=steps0 + own, evaluations=len(rows),
                      last_eval=point(rows[-1]) if rows else None, best_005=point(best) if best else None,
                      state=status_state(run), training_now=pids, resume=resume_command(run, config, own))


def list_runs(root: Path = DEFAULT_ROOT) -> list[Path]:
    """Run directories under ``root`` (those with a ``config.json``), by name."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"no run directory {root}")
    return sorted(p for p in root.iterdir() if (p / "config.json").is_file())


#: Short task names for the table.
TASKS = {"HandManipulateBlockRotateZ-v1": "upstream", "BiHap/RotateZ-v0": "BiHap"}


def table(summaries: list[RunSummary]) -> str:
    """A Markdown table of ``summaries``: task, steps, last and best evaluations (each on the run's
    own task), state, the process running it. "≥" marks steps read from the last evaluation."""
    lines = ["| run | learner, seed | task | env steps (in all) | last eval 0.1 / 0.05 rad | best 0.05 rad "
             "| state | process |", "|---|---|---|---:|---|---|---|---|"]
    for s in summaries:
        last = (f"{s.last_eval['success_0.1']:.2f} / {s.last_eval['success_0.05']:.2f} at "
                f"{s.last_eval['env_steps']:,}" if s.last_eval else "-")
        best = f"{s.best_005['success_0.05']:.2f} at {s.best_005['env_steps']:,}" if s.best_005 else "-"
        bound = "≥ " if s.steps_from == "last evaluation" else ""
        steps = f"{bound}{s.env_steps:,}" + (f" ({bound}{s.total_env_steps:,})" if s.total_env_steps != s.env_steps
                                             else "")
        now = "running (pid " + ", ".join(map(str, s.training_now)) + ")" if s.training_now else "-"
        lines.append(f"| {s.name} | {s.learner}, seed {s.seed} | {TASKS.get(s.env_id, s.env_id)} | {steps} | {last} "
                     f"| {best} | {s.state} | {now} |")
    return "\n".join(lines)
