"""Experiment ``game``: the paper's Table III and its linear mixed-effects model.

5 simulated subjects (A-E, :mod:`bihap_eval.operator`) × trials × {discrete, continuous}
× {feedback on, off}; the fit count (Eq. 10) of each trial; then ``statsmodels``
MixedLM ``score ~ feedback + scene`` with a random intercept per subject: β, standard
error and p of each fixed effect (feedback: 1 = on; scene: 1 = discrete).

**All numbers come from simulated operators, not from people.**

This version runs the closed loop **in-process** (``"over_ros_graph": false``):
:func:`bihap_eval.closed_loop.run_trial` wires the same cores the ROS nodes wrap —
simulated operator, the device emulator's firmware + physics through the wire
protocol (1 kHz), the feedback strategy, the game — around the plant: the real
MuJoCo hand (``bihap_sim.hand_sim.HandSim``) driven by the trained policy
(``--checkpoint``), or with ``--plant stand-in`` the first-order stand-in plant.
The whole ROS graph in lockstep (operator -> emulator -> bridge -> policy -> sim ->
game, + feedback) is what ``./bihap demo`` runs; for 100 trials of 60 s (150 000
control steps through 8 Python processes) it is too slow on this shared 2-core machine,
so the table comes from the in-process loop. Stated in every result.

Trial i of every (subject, scene, feedback) cell has seed ``seed + i`` (on/off trials
share the target schedule). Full run: 5 trials per cell, 60 s trials (the game's
default); ``--quick``: 1 trial per cell, 10 s trials.
"""
from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

NAME = "game"
SUBJECTS = "ABCDE"
SCENES = ("discrete", "continuous")
FULL = {"trials": 5, "duration": None}  # None: the game's default trial length (60 s)
QUICK = {"trials": 1, "duration": 10.0}
SOURCE_NOTE = "simulated operators (bihap_eval.operator), not people"

#: Table III of the paper: (scene, feedback) -> fit counts of subjects A-E.
PAPER_TABLE_III: dict[tuple[str, str], list[int]] = {
    ("discrete", "on"): [573, 597, 593, 569, 602],
    ("discrete", "off"): [577, 619, 558, 494, 584],
    ("continuous", "on"): [441, 488, 558, 506, 529],
    ("continuous", "off"): [378, 482, 518, 424, 552],
}
PAPER_MODEL = {"feedback": {"beta": 26.98, "se": 12.46, "p": 0.030}}


def mixed_model(rows: list[dict]) -> dict:
    """MixedLM score ~ feedback + scene, random intercept per subject.

    ``rows``: dicts with ``fit_count``, ``feedback`` ('on'/'off' or bool), ``scene``
    ('discrete'/'continuous') and ``subject``. Returns per fixed effect β, SE, p (and
    the intercept), the subject variance, n, and whether the fit converged.
    """
    import warnings  # noqa: PLC0415

    import pandas as pd  # noqa: PLC0415
    import statsmodels.formula.api as smf  # noqa: PLC0415

    df = pd.DataFrame({
        "score": [float(r["fit_count"]) for r in rows],
        "feedback": [1 if r["feedback"] in (True, "on", 1) else 0 for r in rows],
        "scene": [1 if r["scene"] == "discrete" else 0 for r in rows],
        "subject": [str(r["subject"]) for r in rows],
    })
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fit = smf.mixedlm("score ~ feedback + scene", df, groups=df["subject"]).fit(reml=True)
    out: dict[str, Any] = {"formula": "score ~ feedback + scene + (1 | subject)",
                           "coding": "feedback: 1 = on; scene: 1 = discrete", "n": int(len(df))}
    for name in ("Intercept", "feedback", "scene"):
        out[name.lower()] = {"beta": float(fit.params[name]), "se": float(fit.bse[name]),
                             "p": float(fit.pvalues[name])}
    out["subject_variance"] = float(fit.cov_re.iloc[0, 0])
    out["converged"] = bool(getattr(fit, "converged", True))
    out["warnings"] = sorted({str(w.message).splitlines()[0] for w in caught})[:5]
    return out


def table_iii(rows: list[dict]) -> list[dict]:
    """Mean fit count per (scene, feedback, subject), beside the paper's."""
    out = []
    for scene in SCENES:
        for fb in ("on", "off"):
            cell = [r for r in rows if r["scene"] == scene and r["feedback"] == fb]
            if not cell:
                continue
            subj = {}
            for s in sorted({r["subject"] for r in cell}):
                subj[s] = float(np.mean([r["fit_count"] for r in cell if r["subject"] == s]))
            paper = dict(zip(SUBJECTS, PAPER_TABLE_III[(scene, fb)]))
            mean = float(np.mean(list(subj.values())))
            pmean = float(np.mean(list(paper.values())))
            out.append({"scene": scene, "feedback": fb, "ours": subj, "ours_mean": mean,
                        "paper": paper, "paper_mean": pmean, "ratio_mean": mean / pmean,
                        "trials": len(cell)})
    return out


def run(opts: Any) -> dict:
    """Run the game experiment (in-process closed loop); the JSON result."""
    from bihap_eval.closed_loop import HandSimPlant, LoopConfig, run_trial  # noqa: PLC0415
    from bihap_eval.game import GameConfig  # noqa: PLC0415
    from bihap_eval.graph_runner import Progress  # noqa: PLC0415

    size = dict(QUICK if opts.quick else FULL)
    trials = int(opts.tests or size["trials"])
    duration = size["duration"] if not opts.steps else opts.steps * 0.04
    seed = 0 if opts.seed is None else int(opts.seed)
    use_hand = bool(opts.checkpoint)
    policy = None
    if use_hand:
        from bihap_policy.policy import Policy  # noqa: PLC0415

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
        "experiment": NAME, "tables": ["III"], "source": SOURCE_NOTE,
        "rows": table_iii(rows), "trials": rows, "model": model, "paper_model": PAPER_MODEL,
        "over_ros_graph": False,
        "how": "in-process closed loop (bihap_eval.closed_loop.run_trial): simulated operator, device emulator "
               "(wire protocol, 1 kHz), feedback strategy, game, plant = "
               + ("MuJoCo hand + policy" if use_hand else "stand-in plant"),
        "trial_duration_s": duration if duration is not None else game_cfg.trial_duration,
        "trials_per_cell": trials, "seed": seed, "quick": bool(opts.quick),
        "checkpoint": opts.checkpoint if use_hand else None, "plot": plot,
        "run_s": round(time.monotonic() - t0, 1),
    }


def table_lines(result: dict) -> list[str]:
    """Table III and the model as Markdown."""
    lines = [f"Table III: fit count per trial ({result['source']}; over the ROS graph: "
             f"{result['over_ros_graph']}; {result['trial_duration_s']:g} s trials)", "",
             "| scene | feedback | " + " | ".join(f"{s} ours / paper" for s in SUBJECTS)
             + " | mean ours | mean paper | ratio |",
             "|---|---|" + "---|" * (len(SUBJECTS) + 3)]
    for r in result["rows"]:
        cells = [f"{r['ours'][s]:.0f} / {r['paper'][s]}" if s in r["ours"] else f"– / {r['paper'][s]}"
                 for s in SUBJECTS]
        lines.append(f"| {r['scene']} | {r['feedback']} | " + " | ".join(cells)
                     + f" | {r['ours_mean']:.0f} | {r['paper_mean']:.0f} | {r['ratio_mean']:.2f} |")
    m = result["model"]
    f = m["feedback"]
    lines += ["", f"MixedLM {m['formula']} (n = {m['n']}): feedback β = {f['beta']:.2f} ± {f['se']:.2f}, "
              f"p = {_p(f['p'])}; scene β = {m['scene']['beta']:.2f} ± {m['scene']['se']:.2f}, "
              f"p = {_p(m['scene']['p'])} (paper: feedback β = 26.98 ± 12.46, p = 0.030)", ""]
    return lines


def _p(p: Any) -> str:
    return "–" if p is None or (isinstance(p, float) and not math.isfinite(p)) else f"{p:.3g}"


__all__ = ["NAME", "PAPER_TABLE_III", "mixed_model", "run", "table_iii", "table_lines"]
