"""Experiment ``game``: the paper's Table III and its linear mixed-effects model.

5 simulated subjects (A-E, :mod:`bihap_eval.simulated_operator.model`) × trials × {discrete, continuous}
× {feedback on, off}; the fit count (Eq. 10) of each trial; then ``statsmodels``
MixedLM ``score ~ feedback + scene`` with a random intercept per subject: β, standard
error and p of each fixed effect (feedback: 1 = on; scene: 1 = discrete).

**All numbers come from simulated operators, not from people.**

Two ways to run it, labelled in the result (``"over_ros_graph"``):

- **over the ROS graph in lockstep** (default; :mod:`bihap_eval.experiments.game.over_graph`): simulated
  operator -> device emulator (pty, 1 kHz physics advanced with /clock) -> device bridge
  -> [conductor: lockstep barrier, EF_t re-stamped] -> policy -> MuJoCo hand (sim_node
  lockstep) -> game + feedback -> bridge -> emulator torque sensor -> operator; one set
  of processes for every trial (sim reset service, game/operator re-configured through
  their parameters between trials), one bag (``<out>/bags/game``), fit counts replayed
  from the bag's poses and cross-checked against the game's recorded score and goals;
- **in-process** (``--in-process``, or ``BIHAP_GAME_IN_PROCESS=1``):
  :func:`bihap_eval.experiments.game.in_process.run_trial` wires the same cores the ROS nodes wrap around
  the plant: the real MuJoCo hand driven by the policy (``--checkpoint``), or without a
  checkpoint the stand-in first-order plant. Much faster (no 8-process round trip per
  step), with the operator and device interleaved every 1 ms instead of every 40 ms.

Trial i of every (subject, scene, feedback) cell has seed ``seed + i`` (on/off trials
share the target schedule). Full run: 5 trials per cell, 60 s trials (the game's
default, 2 s warm-up); ``--quick``: 1 trial per cell, short trials (in-process 10 s;
over the graph :data:`QUICK_GRAPH`); ``--steps N``: N·0.04 s trials; ``--tests N``: N
trials per cell.

``./bihap experiment game`` parses the common experiment options only; until
``--in-process`` is one of them, ``python -m bihap_eval.experiments.game.experiment [--in-process] ...``
takes it (and every ``./bihap experiment`` option) and sets the environment flag.
"""
from __future__ import annotations

import math
import os
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bihap_eval import paper
from bihap_eval.bags.storage import read_bag_decoded
from bihap_eval.experiments import cli as experiments
from bihap_eval.experiments.cli import Options
from bihap_eval.experiments.game import over_graph as eg
from bihap_eval.experiments.game.from_bags import analyse_recorded_trials, operators_label
from bihap_eval.experiments.game.in_process import HandSimPlant, LoopConfig, run_trial
from bihap_eval.game.game import yaw_of
from bihap_eval.game.rules import GameConfig
from bihap_eval.graph.runner import Progress
from bihap_eval.metrics import TIP_TILT_RAD

NAME = "game"
SUBJECTS = "ABCDE"
SCENES = ("discrete", "continuous")
FULL = {"trials": 5, "duration": None}  # None: the game's default trial length (60 s)
QUICK = {"trials": 1, "duration": 10.0}
#: --quick over the ROS graph: 1 trial per cell, 3 s scored after a 1 s warm-up (100 steps a trial)
QUICK_GRAPH = {"trials": 1, "duration": 3.0, "warmup": 1.0}
IN_PROCESS_ENV = "BIHAP_GAME_IN_PROCESS"
SOURCE_NOTE = "simulated operators (bihap_eval.simulated_operator.model), not people"

#: Table III of the paper and its model (:mod:`bihap_eval.paper`).
PAPER_TABLE_III = paper.TABLE_III
PAPER_MODEL = paper.MIXED_MODEL


def mixed_model(rows: list[dict]) -> dict:
    """MixedLM score ~ feedback + scene, random intercept per subject.

    ``rows``: dicts with ``fit_count``, ``feedback`` ('on'/'off' or bool), ``scene``
    ('discrete'/'continuous') and ``subject``. Returns per fixed effect β, SE, p (and
    the intercept), the subject variance, n, and whether the fit converged.
    """

    import statsmodels.formula.api as smf  # noqa: PLC0415 - lazy: statsmodels is slow to import

    df = pd.DataFrame({
        "score": [float(r["fit_count"]) for r in rows],
        "feedback": [1 if r["feedback"] in (True, "on", 1) else 0 for r in rows],
        "scene": [1 if r["scene"] == "discrete" else 0 for r in rows],
        "subject": [str(r["subject"]) for r in rows],
    })
    # only the factors that vary (one scene, or one condition, makes a singular design)
    terms = [t for t in ("feedback", "scene") if df[t].nunique() > 1]
    formula = "score ~ " + (" + ".join(terms) if terms else "1")
    out: dict[str, Any] = {"formula": formula + " + (1 | subject)",
                           "coding": "feedback: 1 = on; scene: 1 = discrete", "n": int(len(df))}
    nan = {"beta": math.nan, "se": math.nan, "p": math.nan}
    if df["subject"].nunique() < 2:
        out.update(error="the mixed model needs at least 2 subjects", intercept=nan, feedback=nan, scene=nan,
                   subject_variance=math.nan, converged=False, warnings=[])
        return out
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            fit = smf.mixedlm(formula, df, groups=df["subject"]).fit(reml=True)
        except (ValueError, np.linalg.LinAlgError) as exc:
            out.update(error=f"MixedLM failed: {exc}", intercept=nan, feedback=nan, scene=nan,
                       subject_variance=math.nan, converged=False, warnings=[])
            return out
    for name in ("Intercept", "feedback", "scene"):
        out[name.lower()] = ({"beta": float(fit.params[name]), "se": float(fit.bse[name]),
                              "p": float(fit.pvalues[name])} if name in fit.params.index else dict(nan))
    out["subject_variance"] = float(fit.cov_re.iloc[0, 0])
    out["converged"] = bool(getattr(fit, "converged", True))
    out["warnings"] = sorted({str(w.message).splitlines()[0] for w in caught})[:5]
    return out


#: What an ours / paper fit-count ratio would have to assume: the paper does not state its trial length.
RATIO_ASSUMPTION = ("fit counts compare only between trials of equal length; the paper does not state its "
                    "trial length, so ours / paper says nothing unless ours ran as long (an assumption)")


def _fit_fraction(trials: list[dict]) -> float | None:
    """Fit count / scored steps, pooled over ``trials`` (None when they do not say how many steps)."""
    steps = sum(int(r.get("scored_steps") or 0) for r in trials)
    return float(sum(r["fit_count"] for r in trials) / steps) if steps else None


def table_iii(rows: list[dict]) -> list[dict]:
    """Mean fit count per (scene, feedback, subject), beside the paper's, with the fit fraction
    (fit count / scored steps) and the scored steps of each cell."""
    out = []
    for scene in SCENES:
        for fb in ("on", "off"):
            cell = [r for r in rows if r["scene"] == scene and r["feedback"] == fb]
            if not cell:
                continue
            subj, frac = {}, {}
            for s in sorted({r["subject"] for r in cell}):
                mine = [r for r in cell if r["subject"] == s]
                subj[s] = float(np.mean([r["fit_count"] for r in mine]))
                frac[s] = _fit_fraction(mine)
            paper = dict(zip(SUBJECTS, PAPER_TABLE_III[(scene, fb)]))
            mean = float(np.mean(list(subj.values())))
            pmean = float(np.mean(list(paper.values())))
            steps = [r.get("scored_steps") for r in cell if r.get("scored_steps")]
            out.append({"scene": scene, "feedback": fb, "ours": subj, "ours_mean": mean,
                        "fit_fraction": frac, "fit_fraction_mean": _fit_fraction(cell),
                        "scored_steps_mean": float(np.mean(steps)) if steps else None,
                        "paper": paper, "paper_mean": pmean, "ratio_mean": mean / pmean,
                        "ratio_assumption": RATIO_ASSUMPTION, "trials": len(cell)})
    return out


def in_process_requested(opts: Options) -> bool:
    """``opts.in_process`` (when the CLI has it) or ``BIHAP_GAME_IN_PROCESS=1``."""

    return bool(getattr(opts, "in_process", False)) or os.environ.get(IN_PROCESS_ENV, "") not in ("", "0")


def run(opts: Options) -> dict:
    """Run the game experiment (over the ROS graph, or in-process when asked); the JSON result."""
    if getattr(opts, "from_bags", None):
        return run_from_bags(opts)
    if in_process_requested(opts):
        return run_in_process(opts)
    return run_over_graph(opts)


def run_from_bags(opts: Options) -> dict:
    """Table III and the model from recorded trials (people at the station or simulated operators).

    The same replay as :func:`run_over_graph` (:mod:`bihap_eval.experiments.game.from_bags`); who played is
    what the bags' metadata says.
    """

    root = Path(opts.from_bags)
    t0 = time.monotonic()
    a = analyse_recorded_trials(root)
    rows = a["rows"]
    if not rows:
        raise RuntimeError(f"no scored game trial in {root} ({a['bags']} bag(s); skipped: "
                           f"{[s['reason'] for s in a['skipped']][:5]})")
    who = operators_label(a["operators"])
    durations = sorted({r["trial_duration_s"] for r in rows})
    return {
        "experiment": NAME, "tables": ["III"], "operators": who,
        "source": f"{who} (recorded trials in {root}, metadata bihap.operators)",
        "rows": table_iii(rows), "trials": rows, "model": mixed_model(rows), "paper_model": PAPER_MODEL,
        "over_ros_graph": True, "mode": "from bags", "from_bags": str(root), "bags": a["bags"],
        "skipped": a["skipped"],
        "how": "recorded bags replayed: per trial, the poses from its first /bihap/game/score to its final one "
               "through bihap_eval.game.rules.play (bihap_eval.experiments.game.over_graph.replay_trial), "
               "cross-checked with the "
               "node's final score",
        "metrics_source": f"bags under {root}",
        "cross_check": {"node_matches_bag": int(sum(r["node_matches_bag"] for r in rows)), "trials": len(rows),
                        "goal_max_abs_diff": max((r["goal_max_abs_diff"] or 0.0) for r in rows)},
        "trial_duration_s": durations[0] if len(durations) == 1 else durations,
        "trials_per_cell": None, "seed": None, "quick": False, "checkpoint": getattr(opts, "checkpoint", None),
        "plot": None, "run_s": round(time.monotonic() - t0, 1),
    }


def run_over_graph(opts: Options) -> dict:
    """The lockstep ROS graph version (:mod:`bihap_eval.experiments.game.over_graph`); fit counts from the bag."""

    size = dict(QUICK_GRAPH) if opts.quick else {**FULL, "warmup": None}
    trials = int(opts.tests or size["trials"])
    duration = size["duration"] if not opts.steps else opts.steps * 0.04
    warmup = size["warmup"]
    seed = 0 if opts.seed is None else int(opts.seed)
    plans = eg.make_plans(SUBJECTS, SCENES, trials, seed)
    t0 = time.monotonic()
    info = eg.run_graph(opts, plans, duration, warmup, progress_label=NAME)
    rows = eg.trials_from_bag(Path(info["bag"]), plans, duration, warmup)
    model = mixed_model(rows)
    g = GameConfig(scene="discrete", **({} if duration is None else {"trial_duration": duration}),
                   **({} if warmup is None else {"warmup": warmup}))
    plot = _plot_from_bag(Path(info["bag"]), plans, rows)
    return {
        "experiment": NAME, "tables": ["III"], "source": SOURCE_NOTE, "operators": "simulated operators",
        "rows": table_iii(rows), "trials": rows, "model": model, "paper_model": PAPER_MODEL,
        "over_ros_graph": True, "mode": "lockstep",
        "how": "ROS graph in lockstep (bihap_eval.experiments.game.over_graph): simulated_operator -> "
               "device_emulator (pty, "
               "1 kHz, /clock) -> device_bridge -> conductor (barrier, EF_t re-stamped) -> policy_node -> "
               "sim_node (MuJoCo hand) -> game + feedback_node -> bridge -> emulator torque sensor -> operator",
        "metrics_source": f"bag {info['bag']}: {eg.POSE_TOPIC} yaw replayed through bihap_eval.game.rules.play per "
                          f"trial; cross-checked with {eg.SCORE_TOPIC} (final fit_count) and {eg.GOAL_TOPIC}",
        "bag": info["bag"], "cross_check": {
            "node_matches_bag": int(sum(r["node_matches_bag"] for r in rows)), "trials": len(rows),
            "t0_is_reset_observation": int(sum(r["t0_is_reset_observation"] for r in rows)),
            "goal_max_abs_diff": max((r["goal_max_abs_diff"] or 0.0) for r in rows) if rows else None},
        "trial_duration_s": g.trial_duration, "warmup_s": g.warmup,
        "trials_per_cell": trials, "seed": seed, "quick": bool(opts.quick), "checkpoint": opts.checkpoint,
        "plant": "MuJoCo hand (sim_node) + policy (policy_node)", "plot": plot,
        "startup_s": info.get("startup_s"), "run_s": info.get("run_s"), "steps_per_s": info.get("steps_per_s"),
        "step_wall_ms_median": info.get("step_wall_ms_median"), "barrier_part_ms": info.get("barrier_part_ms"),
        "barrier_misses": info.get("barrier_misses"), "ef_unreadable": info.get("ef_unreadable"),
        "barrier_missed_steps": info.get("barrier_missed_steps"),
        "warm_up_misses": info.get("warm_up_misses"), "warm_up_republished": info.get("warm_up_republished"),
        "repeated_observations": info.get("repeated_observations"),
        "timeout_warnings": info.get("timeout_warnings"),
        "exit_codes": info.get("exit_codes"),
        "total_s": round(time.monotonic() - t0, 1),
    }


def _plot_from_bag(bag: Path, plans: list, rows: list[dict]) -> dict | None:
    """The first discrete feedback-on trial's goal and cube yaw (from the bag) for the report."""

    pick = next((p for p in plans if p.scene == "discrete" and p.feedback and p.t0_ns >= 0), None)
    if pick is None:
        return None
    lo, hi = pick.t0_ns, pick.t_end_ns
    series: dict[str, dict[int, float]] = {"/bihap/task/goal": {}, "/bihap/object/pose": {},
                                           "/bihap/end_effect_target": {}}
    for m in read_bag_decoded(bag, list(series)):
        s = int(m.msg.header.stamp.sec) * 1_000_000_000 + int(m.msg.header.stamp.nanosec)
        if lo <= s <= hi:
            series[m.topic].setdefault(s, yaw_of(m.msg.pose.orientation))
    ts = sorted(series["/bihap/object/pose"])[:1500]
    def col(topic: str) -> list:
        return [round(float(series[topic].get(s, math.nan)), 5) for s in ts]
    return {"t": [round((s - lo) * 1e-9, 3) for s in ts], "goal": col("/bihap/task/goal"),
            "object_yaw": col("/bihap/object/pose"), "end_effect_target": col("/bihap/end_effect_target"),
            "subject": pick.subject, "scene": pick.scene}


def run_in_process(opts: Options) -> dict:
    """Run the game experiment (in-process closed loop); the JSON result."""

    size = dict(QUICK if opts.quick else FULL)
    trials = int(opts.tests or size["trials"])
    duration = size["duration"] if not opts.steps else opts.steps * 0.04
    seed = 0 if opts.seed is None else int(opts.seed)
    use_hand = bool(opts.checkpoint)
    policy = None
    if use_hand:
        from bihap_policy.policy import Policy  # noqa: PLC0415 - lazy: bihap_policy imports torch

        policy = Policy.load(opts.checkpoint)
    cells = [(sc, s, fb) for sc in SCENES for s in SUBJECTS for fb in (True, False)]
    prog = Progress(NAME, len(cells) * trials, unit="trials", period=5.0, enabled=not opts.quiet)
    rows: list[dict] = []
    plot = None
    t0 = time.monotonic()
    for n, (scene, name, fb) in enumerate(cells):
        for i in range(trials):
            game = GameConfig(scene=scene) if duration is None else GameConfig(scene=scene,
                                                                             trial_duration=duration)
            plant = HandSimPlant(policy.act, seed=seed + i) if policy is not None else None
            res = run_trial(LoopConfig(scene=scene, subject=name, feedback_enabled=fb, seed=seed + i,
                                       game=game), plant)
            row = res.summary()
            row["plant"] = "HandSim + policy" if use_hand else "stand-in first-order plant"
            row["trial"] = i
            rows.append(row)
            if plot is None and scene == "discrete" and fb:
                tr = res.trace
                keys = [k for k in ("t", "goal", "object_yaw", "hand_yaw", "torque_command") if k in tr]
                plot = {k: [round(float(x), 5) for x in np.asarray(tr[k])[:1500]] for k in keys}
                plot["subject"], plot["scene"] = name, scene
            if plant is not None:
                plant.sim.close()
            prog.update(n * trials + i + 1, f"{scene} {name} feedback {'on' if fb else 'off'}: "
                        f"fit {row['fit_count']}")
    model = mixed_model(rows)
    game_cfg = GameConfig(scene="discrete")
    return {
        "experiment": NAME, "tables": ["III"], "source": SOURCE_NOTE, "operators": "simulated operators",
        "rows": table_iii(rows), "trials": rows, "model": model, "paper_model": PAPER_MODEL,
        "over_ros_graph": False,
        "how": "in-process closed loop (bihap_eval.experiments.game.in_process.run_trial): simulated operator, "
               "device emulator "
               "(wire protocol, 1 kHz), feedback strategy, game, plant = "
               + ("MuJoCo hand + policy" if use_hand else "stand-in plant"),
        "trial_duration_s": duration if duration is not None else game_cfg.trial_duration,
        "trials_per_cell": trials, "seed": seed, "quick": bool(opts.quick),
        "checkpoint": opts.checkpoint if use_hand else None, "plot": plot,
        "run_s": round(time.monotonic() - t0, 1),
    }


def _frac(row: dict) -> str:
    f = row.get("fit_fraction_mean")
    return "–" if f is None else f"{f:.3f}"


def _steps(row: dict) -> str:
    n = row.get("scored_steps_mean")
    return "–" if n is None else f"{n:.0f}"


def table_lines(result: dict) -> list[str]:
    """Table III and the model as Markdown."""
    who = result.get("operators", "simulated operators")
    dur = result["trial_duration_s"]
    dur_text = f"{dur:g} s" if isinstance(dur, (int, float)) else ", ".join(f"{d:g}" for d in dur) + " s"
    subjects = sorted({s for r in result["rows"] for s in r["ours"]})
    paper_cols = set(subjects) <= set(SUBJECTS)   # simulated subjects A-E sit beside the paper's A-E
    if who == "people":
        note = "**All numbers below come from people at the operator station (the bags' metadata).**"
    elif who == "simulated operators":
        note = ("**All numbers below come from simulated operators (bihap_eval.simulated_operator.model), "
                "not from people.**")
    else:
        note = f"**The numbers below come from {who} (the bags' metadata).**"
    # who played is said once, in the note below the title
    lines = [f"Table III: fit count per trial (over the ROS graph: {result['over_ros_graph']}; {dur_text} trials)",
             "", note, ""]
    if paper_cols:
        lines += ["| scene | feedback | " + " | ".join(f"{s} ours / paper" for s in SUBJECTS)
                  + " | mean ours | mean paper | fit fraction ours | scored steps |",
                  "|---|---|" + "---|" * (len(SUBJECTS) + 4)]
    else:
        lines += ["| scene | feedback | " + " | ".join(subjects)
                  + " | mean ours | trials | mean paper | fit fraction ours | scored steps |",
                  "|---|---|" + "---|" * (len(subjects) + 5)]
    for r in result["rows"]:
        if paper_cols:
            cells = [f"{r['ours'][s]:.0f} / {r['paper'][s]}" if s in r["ours"] else f"– / {r['paper'][s]}"
                     for s in SUBJECTS]
            lines.append(f"| {r['scene']} | {r['feedback']} | " + " | ".join(cells)
                         + f" | {r['ours_mean']:.0f} | {r['paper_mean']:.0f} | {_frac(r)} | {_steps(r)} |")
        else:
            cells = [f"{r['ours'][s]:.0f}" if s in r["ours"] else "–" for s in subjects]
            lines.append(f"| {r['scene']} | {r['feedback']} | " + " | ".join(cells)
                         + f" | {r['ours_mean']:.0f} | {r['trials']} | {r['paper_mean']:.0f} | "
                         f"{_frac(r)} | {_steps(r)} |")
    lines += ["", "Fit counts compare only between trials of equal length: the paper does not state its "
              "trial length, so no ours / paper ratio is shown (the JSON's ratio_mean assumes equal lengths).", ""]
    trials = result.get("trials") or []
    if trials and "dropped" in trials[0]:
        fell = sum(bool(t.get("dropped")) for t in trials)
        tipped = (f"; it tipped past {math.degrees(TIP_TILT_RAD):g}° without falling in "
                  f"{sum(bool(t.get('tipped')) for t in trials)}"
                  if "tipped" in trials[0] else "")
        lines += [f"The cube fell in {fell} of {len(trials)} trials{tipped}.", ""]
    m = result["model"]
    f = m["feedback"]
    if m.get("error"):
        lines += ["", f"MixedLM {m['formula']} (n = {m['n']}): not fitted: {m['error']} "
                  "(paper: feedback β = 26.98 ± 12.46, p = 0.030)", ""]
    else:
        sc = m["scene"]
        scene = (f"scene β = {_num(sc['beta'])} ± {_num(sc['se'])}, p = {_p(sc['p'])}"
                 if _finite(sc["beta"]) else "scene not in the model (one scene)")
        fb = (f"feedback β = {_num(f['beta'])} ± {_num(f['se'])}, p = {_p(f['p'])}" if _finite(f["beta"])
              else "feedback not in the model (one condition)")
        lines += ["", f"MixedLM {m['formula']} (n = {m['n']}): {fb}; {scene} "
                  "(paper: feedback β = 26.98 ± 12.46, p = 0.030)", ""]
    if result.get("skipped"):
        lines += [f"Skipped: {len(result['skipped'])} trial(s)/bag(s): "
                  + "; ".join(sorted({s['reason'] for s in result['skipped']})), ""]
    return lines


def _finite(x: Any) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


def _num(x: Any) -> str:
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.2f}"


def _p(p: Any) -> str:
    return "–" if p is None or (isinstance(p, float) and not math.isfinite(p)) else f"{p:.3g}"


def main(argv: list[str] | None = None) -> int:
    """``python -m bihap_eval.experiments.game.experiment [--in-process] [./bihap experiment options]``."""


    args = list(sys.argv[1:] if argv is None else argv)
    if "--in-process" in args:
        args = [a for a in args if a != "--in-process"]
        os.environ[IN_PROCESS_ENV] = "1"
    return experiments.main(["game", *args])


__all__ = ["NAME", "PAPER_TABLE_III", "QUICK_GRAPH", "in_process_requested", "main", "mixed_model", "run",
           "run_from_bags", "run_in_process", "run_over_graph", "table_iii", "table_lines"]


if __name__ == "__main__":
    raise SystemExit(main())
