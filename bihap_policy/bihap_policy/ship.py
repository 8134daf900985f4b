"""Ship a trained checkpoint as the package's default policy, with measured metadata.

``./bihap policy select --candidates RUN/a.pt RUN/b.pt ... --out RUN/selection.json`` scores
candidates on the *selection* seed block; ``./bihap policy ship --checkpoint RUN/a.pt --selection
RUN/selection.json`` then evaluates the winner once on the *report* block (the upstream task:
success, drops, hold, 95 % intervals) and with the Table I/II tracking protocol, and writes
``bihap_policy/data/rotate_z/policy.pt`` (actor + normaliser + config) and ``metadata.json``
(env id/version, training steps and wall time, package versions, evaluation results, the
commands that produced them, and the run's resume-time config changes from ``overrides.log``).
A candidate is one of our training checkpoints (``*.pt``) or a library learner's SB3 model
(``*.zip`` of ``scripts/train_sb3.py``); the latter ships as its exported actor
(:mod:`bihap_policy.sb3_actor`), which the policy node runs with torch alone.
"""
from __future__ import annotations

import csv
import datetime as dt
import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from bihap_common.provenance import sha256_file, short_revision
from bihap_policy.checkpoint import package_versions, read_config_changes, read_sessions, save_policy_file
from bihap_policy.evaluation import evaluate_standard_task
from bihap_policy.policy import SHIPPED_POLICY, Policy
from bihap_policy.sb3_actor import SB3_ACTOR_FORMAT, is_sb3_zip, read_sb3_zip
from bihap_policy.seeds import PERIODIC_EVAL_BASE, REPORT_BASE, SELECTION_BASE, TRAIN_MAX, block_of


def sha256_of(path: Path) -> str:
    """Hex sha256 of a file's bytes (:func:`bihap_common.provenance.sha256_file`)."""
    return sha256_file(path)


def ship(checkpoint: Path, *, episodes: int = 200, seed: int = REPORT_BASE,
         out: Path = SHIPPED_POLICY, note: str = "", selection: Path | None = None,
         tracking: Callable[[Callable[[np.ndarray, np.ndarray], np.ndarray]], list[dict]] | None = None,
         tracking_command: str = "") -> dict:
    """Evaluate ``checkpoint`` once on the report block and write the shipped policy + metadata.

    ``selection``: the ``policy select`` file that chose ``checkpoint`` (its candidates, their
    selection-block scores and the reason go into the metadata); the checkpoint must be its winner.
    ``tracking(act)``: the paper's Table I/II rows for the policy (``./bihap policy ship`` passes
    ``bihap_eval.experiments.policy_tracking.run_paper_tracking``), recorded with
    ``tracking_command``; None records no tracking. The tracking tables are measured after the
    choice and never take part in it.
    """
    import bihap_sim  # noqa: PLC0415 - lazy: bihap_sim imports gymnasium (and MuJoCo)

    source = _training_source(Path(checkpoint))
    chosen = None
    if selection is not None:
        chosen = json.loads(Path(selection).read_text())
        if Path(chosen["winner"]["checkpoint"]) != Path(checkpoint):
            raise ValueError(f"{selection} chose {chosen['winner']['checkpoint']}, not {checkpoint}")
    if block_of(seed) in ("training", "periodic", "selection"):
        raise ValueError(f"seed {seed} is in the {block_of(seed)} block; report numbers use the report block")
    policy = Policy.load(checkpoint)
    success = evaluate_standard_task(policy.act, "upstream", episodes, seed)
    tracking_rows = tracking(policy.act) if tracking is not None else None
    counters = source["counters"]
    run_dir = Path(checkpoint).parent
    # only the changes the checkpoint was trained under (a best.pt can predate later ones)
    changes = [c for c in read_config_changes(run_dir) if c["env_steps"] <= counters["env_steps"]]
    wall = counters.get("wall_time_s")
    meta = {
        "env_id": bihap_sim.ENV_ID, "env_version": bihap_sim.ENV_VERSION,
        "train_env_id": source["config"]["env_id"],
        "base_env": "gymnasium-robotics HandManipulateBlockRotateZ-v1 model",
        "algorithm": source["algorithm"],
        "env_steps": counters["env_steps"], "env_steps_in_all": _env_steps_in_all(source),
        "episodes": counters.get("episodes"), "updates": counters.get("updates"),
        "training_wall_time_s": round(wall, 1) if wall is not None else None,
        "training_resumes": counters.get("resumes"),
        "source_checkpoint": str(checkpoint), "source_checkpoint_sha256": sha256_of(checkpoint),
        "shipped_at": dt.datetime.now(dt.timezone.utc).isoformat(),
        "git_revision": short_revision(Path(__file__).resolve().parent), "training_sessions": read_sessions(run_dir),
        "versions": package_versions(), "note": note,
        "seed_blocks": {"training": f"< {TRAIN_MAX}", "periodic": PERIODIC_EVAL_BASE,
                        "selection": SELECTION_BASE, "report": seed},
        "selection": chosen,
        "evaluation": {"standard_rotate_z": success,
                       "command": f"./bihap policy eval --env upstream --checkpoint {checkpoint} "
                                  f"--episodes {episodes} --seed {seed} --json"},
        "tracking": {"rows": tracking_rows, "command": tracking_command} if tracking_rows is not None else None,
        "train_config": source["config"],
        "train_config_changes": changes,
    }
    save_policy_file(out, source["payload"], source["policy_config"], meta, source["format"])
    out.with_name("metadata.json").write_text(json.dumps(meta, indent=2) + "\n")
    return meta


def select(candidates: list[Path], *, episodes: int = 200, seed: int = SELECTION_BASE, workers: int = 1,
           tracking: Callable[[Callable[[np.ndarray, np.ndarray], np.ndarray]], list[dict]] | None = None,
           tracking_seeds: tuple[int, int] | None = None, tracking_command: str = "") -> dict:
    """Evaluate each candidate on the selection block and choose one (see :data:`SELECTION_RULE`).

    ``workers`` > 1 scores that many candidates at a time, each in its own process on one torch
    thread; every candidate sees the same episodes either way, so the scores do not depend on it.

    ``tracking(act)``: Table I/II-style rows (``bihap_eval``'s ``run_paper_tracking``, picklable
    for the workers) on seeds ``tracking_seeds`` = (first, last), which must lie in the selection
    block too: the score then adds :func:`tracking_score` (:data:`SELECTION_RULE_TRACKING`). The
    tracking *tables* we report (seeds 2,000,000+) never take part.
    """
    if block_of(seed) != "selection":
        raise ValueError(f"seed {seed} is not in the selection block ({SELECTION_BASE}...)")
    if tracking is not None:
        if tracking_seeds is None or any(block_of(s) != "selection" for s in tracking_seeds):
            raise ValueError(f"tracking seeds {tracking_seeds} must lie in the selection block "
                             f"({SELECTION_BASE}...): the reported tracking tables use 2,000,000+")
        lo, hi = tracking_seeds
        if lo <= seed + episodes - 1 and seed <= hi:
            raise ValueError(f"tracking seeds {lo}..{hi} overlap the selection episodes {seed}..{seed + episodes - 1}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    paths = [Path(c) for c in candidates]
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:  # before any evaluation, not after an hour of them
        raise FileNotFoundError(f"candidate checkpoint(s) not found: {', '.join(missing)}")
    if workers == 1:
        results = (_score_candidate(p, episodes, seed, tracking) for p in paths)
        rows = [_report_row(r) for r in results]
    else:
        import concurrent.futures  # noqa: PLC0415 - only the parallel path needs it
        import multiprocessing  # noqa: PLC0415

        with concurrent.futures.ProcessPoolExecutor(
                max_workers=min(workers, len(paths)), mp_context=multiprocessing.get_context("spawn"),
                initializer=torch.set_num_threads, initargs=(1,)) as pool:
            rows = [_report_row(r) for r in pool.map(_score_candidate, paths, [episodes] * len(paths),
                                                      [seed] * len(paths), [tracking] * len(paths))]
    winner = max(rows, key=lambda r: r["score"])
    extra = {} if tracking is None else {"tracking_seeds": list(tracking_seeds), "tracking_command": tracking_command}
    rule = SELECTION_RULE if tracking is None else SELECTION_RULE_TRACKING
    return {"rule": rule, "episodes": episodes, "seed_first": seed, **extra, "candidates": rows,
            "winner": {"checkpoint": winner["checkpoint"], "score": winner["score"]},
            "reason": f"highest selection score {winner['score']:.4f} of {len(rows)} candidates",
            "git_revision": short_revision(Path(__file__).resolve().parent),
            "utc": dt.datetime.now(dt.timezone.utc).isoformat()}


def _score_candidate(path: Path, episodes: int, seed: int, tracking: Callable | None = None) -> dict:
    """One candidate's selection row: its upstream-task statistics on ``episodes`` episodes from
    ``seed`` and :func:`selection_score` of them, plus :func:`tracking_score` of ``tracking``'s rows
    when given (top level, so a worker process can run it)."""
    policy = Policy.load(path)  # ours (.pt) or a library learner's (.zip)
    stats = evaluate_standard_task(policy.act, "upstream", episodes, seed)
    row = {"checkpoint": str(path), "sha256": sha256_of(path),
           "env_steps": int(policy.metadata.get("env_steps") or 0), "scores": stats,
           "score": selection_score(stats)}
    if tracking is not None:
        rows = tracking(policy.act)
        row["tracking"] = [{k: r[k] for k in ("waveform", "amplitude", "omega", "tests", "ours", "paper")}
                           for r in rows]
        row["upstream_score"], row["tracking_score"] = row["score"], tracking_score(rows)
        row["score"] = row["upstream_score"] + row["tracking_score"]
    return row


def _report_row(row: dict) -> dict:
    """Print one scored candidate (progress on a long selection) and return it."""
    stats = row["scores"]
    extra = "" if "tracking_score" not in row else (
        f", tracking {row['tracking_score']:.3f} (RMSE/paper "
        + " ".join(f"{r['ours']['rmse'] / r['paper']['rmse']:.2f}" for r in row["tracking"])
        + f", drops {sum(r['ours']['drops'] for r in row['tracking'])})")
    print(f"[select] {row['checkpoint']}: 0.1 rad {stats['success_rate_0.1']:.3f}, 0.05 rad "
          f"{stats['success_rate_0.05']:.3f}, hold {stats['hold_fraction']:.3f}, drops {stats['drop_rate']:.3f}"
          f"{extra}; score {row['score']:.3f}", flush=True)
    return row


def _env_steps_in_all(source: dict) -> int:
    """The checkpoint's env steps including every warm start's source before it
    (:func:`bihap_policy.plots.source_in_all` of the config's ``extra.init_from``)."""
    from bihap_policy.plots import source_in_all  # noqa: PLC0415 - only ship needs it

    init = (source["config"].get("extra") or {}).get("init_from") if isinstance(source["config"], dict) else None
    return int(source["counters"]["env_steps"]) + (source_in_all(init)[0] if init else 0)


def _training_source(checkpoint: Path) -> dict:
    """What :func:`ship` writes and records of ``checkpoint``: one of our training checkpoints
    (``*.pt`` with ``agent``) or a library learner's SB3 model (``*.zip`` of ``train_sb3.py``,
    its run's ``config.json`` and ``metrics.csv`` beside it).

    Returns ``payload``, ``policy_config`` (what ``Policy.load`` needs), ``format``, ``config``
    (the training config), ``counters`` (env steps, updates, wall time where known) and
    ``algorithm`` (in words).
    """
    if checkpoint.suffix == ".zip" or is_sb3_zip(checkpoint):
        payload, policy_config, src = read_sb3_zip(checkpoint)
        cfg_path = checkpoint.parent / "config.json"
        if not cfg_path.is_file():
            raise ValueError(f"no config.json beside {checkpoint} (train_sb3.py writes one)")
        cfg = json.loads(cfg_path.read_text())
        relative = bool(cfg.get("hyperparameters", {}).get("relative_quat", False))
        if (cfg.get("algo"), relative) != (policy_config["algo"], policy_config["relative_quat"]):
            raise ValueError(f"{cfg_path} describes {cfg.get('algo')} (relative_quat={relative}), the model beside it "
                             f"is {policy_config['algo']} (relative_quat={policy_config['relative_quat']})")
        counters = {"env_steps": src["env_steps"], "updates": src["updates"]}
        state = checkpoint.parent / "state.json"
        if state.is_file():  # the run's counters, when they are the model's (last.zip)
            st = json.loads(state.read_text())
            if int(st.get("env_steps", -1)) == src["env_steps"]:
                counters.update(episodes=st.get("episodes"), wall_time_s=st.get("wall_time_s"),
                                resumes=max(int(st.get("sessions", 1)) - 1, 0))
        metrics = checkpoint.parent / "metrics.csv"
        if "wall_time_s" not in counters and metrics.is_file():
            with metrics.open() as f:  # a periodic evaluation row at the model's step (best.zip)
                for row in csv.DictReader(f):
                    if int(float(row["env_steps"])) == src["env_steps"]:
                        counters.update(episodes=int(float(row["episodes"])), wall_time_s=float(row["wall_time_s"]))
        name = cfg.get("learner") or cfg.get("algo", "sb3")  # train_sb3 names the input change in it
        return {"payload": payload, "policy_config": policy_config, "format": SB3_ACTOR_FORMAT, "config": cfg,
                "counters": counters, "algorithm": name}
    d = torch.load(checkpoint, map_location="cpu", weights_only=False)
    if not isinstance(d, dict) or "agent" not in d:
        raise ValueError(f"{checkpoint} is not a training checkpoint (no 'agent') nor an SB3 model (.zip)")
    agent = d["agent"]
    return {"payload": {"actor": {k: v.numpy() for k, v in agent["actor"].items()}, "inputs": agent["inputs"]},
            "policy_config": d["config"], "format": "bihap-policy-v1", "config": d["config"],
            "counters": d["counters"],
            "algorithm": "DDPG + HER (future, k=4)" + (" + twin critics" if d["config"].get("twin_critics") else "")}


#: How ``select`` ranks candidates (selection block only).
SELECTION_RULE = "mean of success at 0.1 rad, success at 0.05 rad and hold fraction, minus the drop rate"


def selection_score(stats: dict) -> float:
    """The number :data:`SELECTION_RULE` describes (higher is better)."""
    hold = 0.0 if math.isnan(stats["hold_fraction"]) else stats["hold_fraction"]
    return (stats["success_rate_0.1"] + stats["success_rate_0.05"] + hold) / 3.0 - stats["drop_rate"]


#: How ``select`` ranks candidates when it also runs tracking tests (selection block only).
SELECTION_RULE_TRACKING = (SELECTION_RULE + "; plus the tracking score: the mean over the Table I/II "
                           "conditions of min(1, paper RMSE / our RMSE), minus the fraction of tracking "
                           "tests in which the cube fell")


def tracking_score(rows: list[dict]) -> float:
    """The tracking term of :data:`SELECTION_RULE_TRACKING` (at most 1: every row at or below the
    paper's RMSE and no drops). ``rows``: ``run_paper_tracking`` rows (``ours``: ``rmse`` rad and
    ``drops``; ``paper``: ``rmse``; ``tests``); a row without a finite RMSE scores 0."""
    if not rows:
        raise ValueError("no tracking rows")
    terms = []
    for r in rows:
        ours, paper = float(r["ours"]["rmse"]), float(r["paper"]["rmse"])
        terms.append(min(1.0, paper / ours) if math.isfinite(ours) and ours > 0 else (1.0 if ours == 0 else 0.0))
    drops = sum(int(r["ours"]["drops"]) for r in rows) / sum(int(r["tests"]) for r in rows)
    return float(np.mean(terms)) - drops
