"""Library learner for the issue-12 comparison: sb3-contrib TQC (or SB3 TD3) + SB3's HerReplayBuffer.

    ./bihap python bihap_policy/scripts/train_sb3.py --run-dir DIR --algo tqc|td3 --total-steps N \
        [--seed S] [--eval-every-steps 50000] [--eval-episodes 100] [--set key=value ...] [--quiet]

Trains on Gymnasium-Robotics' own ``HandManipulateBlockRotateZ-v1`` (upstream sparse reward and
goals, 100-step episodes: the env is built by ``bihap_policy.rollout.make_env`` from the
``policy eval --env upstream`` config, as our trainer's upstream runs are) and is measured the way
our trainer is: at the first episode end at or after each multiple of ``--eval-every-steps`` env steps
(the multiple itself unless a stop request cut an episode), ``--eval-episodes`` deterministic episodes on
the periodic seed block (``seeds.PERIODIC_EVAL_BASE + i``, the seeds our trainer's worker 0 uses),
success at the last step at 0.1 and 0.05 rad (upstream sign-sensitive distance), through
``bihap_policy.evaluation.evaluate_standard_task(env="upstream")``, the function behind
``./bihap policy eval --env upstream``. Training resets are seeded from the run seed (< 10^6).

Recipe (``RECIPES``; every value is in ``DIR/config.json``; ``--set key=value`` changes one for a
new run): RL-Zoo's TQC + HER settings for the Fetch tasks (DLR-RM/rl-baselines3-zoo
``hyperparams/tqc.yml`` at 00d7cd9b, ``FetchPush-v1`` / ``FetchSlide-v1``: MultiInputPolicy, net_arch
[512, 512, 512] with 2 critics, buffer 1e6, gamma 0.95, lr 1e-3, tau 0.05, HER 'future' with
n_sampled_goal 4, one gradient step per env step; learning_starts 1000 from its ``FetchReach-v1``
entry; TQC's own defaults for the rest: 25 quantiles, 2 dropped per net, automatic entropy), with
**batch 512 instead of the Zoo's 2048**: on this 2-core CPU one batch-2048 update costs ~3.5x a
batch-512 one (measured, ``bihap_policy/README.md``), which would put 1 M env steps at days.
``--set batch_size=2048`` gives the Zoo's value. No observation normalisation and no
TimeFeatureWrapper (that revision's Fetch entries use neither, later ones add the wrapper; our
trainer sees no time feature either).
``--set relative_quat=true`` (session 19) adds the goal-relative quaternion ``q_g * conj(q_c)`` to the
actor's and critics' inputs, computed in the network from the sampled (relabelled) goal
(``bihap_policy.sb3_inputs.GoalRelativeExtractor``): the one change of our trainer's
``relative_quat`` arm, on this learner.
TD3 uses the same numbers with N(0, 0.2) action noise (our trainer's noise_eps) and SB3's TD3
defaults (policy delay 2, target noise 0.2 clipped at 0.5).

``DIR`` holds ``config.json`` (hyperparameters, seeds, evaluation protocol, package versions, git
revision), ``sessions.log`` (one JSON line per start: time, revision, env steps at start, the
session's ``--torch-threads``: compute only, a resumed run may change it),
``metrics.csv`` (one row per evaluation; the columns of our trainer's ``metrics.csv`` that
``scripts/compare_runs.py`` plots, and more), ``state.json`` (counters), ``last.zip`` (model +
optimisers, ``model.save``), ``replay_buffer.pkl`` (``save_replay_buffer``; large, never committed)
and ``best.zip`` (the best periodic evaluation at 0.05 rad). A checkpoint (all three files, each
written to a temporary file and renamed) is taken every ``--checkpoint-minutes`` at an episode end,
after each evaluation, at the end, and at SIGTERM / SIGINT (exit code 130; a second signal stops at
once, leaving the previous checkpoint). Re-running the same command resumes; arguments that
disagree with ``config.json`` are refused (exit 2). Without ``replay_buffer.pkl`` (a fresh checkout
of a committed run) it resumes with an empty buffer, collects ``learning_starts`` random steps
again and says so in ``sessions.log``.
"""
from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import signal
import sys
import threading
import time
import warnings
from collections import deque
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import torch
from sb3_contrib import TQC
from stable_baselines3 import TD3, HerReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import NormalActionNoise

from bihap_policy.checkpoint import append_metrics_row, code_revision, package_versions
from bihap_policy.evaluation import ENVS, evaluate_standard_task
from bihap_policy.rollout import make_env
from bihap_policy.sb3_actor import ACHIEVED_GOAL
from bihap_policy.seeds import PERIODIC_EVAL_BASE, TRAIN_MAX

PROG = "train_sb3"
ENV_CFG = ENVS["upstream"]  # HandManipulateBlockRotateZ-v1, 100 steps: what `policy eval --env upstream` runs

_COMMON = {
    "learning_rate": 1e-3, "buffer_size": 1_000_000, "batch_size": 512, "gamma": 0.95, "tau": 0.05,
    "learning_starts": 1000, "train_freq": 1, "gradient_steps": 1, "net_arch": [512, 512, 512],
    "n_critics": 2, "n_sampled_goal": 4, "goal_selection_strategy": "future", "relative_quat": False,
}
RECIPES: dict[str, dict[str, Any]] = {
    "tqc": {**_COMMON, "n_quantiles": 25, "top_quantiles_to_drop_per_net": 2, "ent_coef": "auto"},
    "td3": {**_COMMON, "action_noise_std": 0.2, "policy_delay": 2, "target_policy_noise": 0.2,
            "target_noise_clip": 0.5},
}
#: config.json keys that must agree with the arguments of a resumed run.
CHECKED = ("algo", "env_id", "episode_steps", "seed", "hyperparameters", "eval_every_steps", "eval_episodes")
#: metrics.csv columns: our trainer's first ones (same names), then this learner's own.
CSV_FIELDS = ["env_steps", "episodes", "updates", "wall_time_s", "success_rate_0.1", "success_rate_0.05",
              "final_distance_mean", "train_success", "critic_loss", "actor_loss", "steps_per_s",
              "updates_per_s", "drop_rate", "hold_fraction", "ent_coef", "eval_s"]
DEFAULTS = {"seed": 1, "eval_every_steps": 50_000, "eval_episodes": 100}

#: Set by SIGTERM / SIGINT while training: checkpoint and stop at the next env step.
STOP = threading.Event()


class UsageError(Exception):
    """Bad arguments: one line on stderr, exit 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, not argparse's usage block
        raise UsageError(message)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = _Parser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run-dir", type=Path, required=True, help="run directory (created, or resumed)")
    p.add_argument("--algo", required=True, choices=sorted(RECIPES), help="tqc (sb3-contrib) or td3 (SB3)")
    p.add_argument("--total-steps", type=int, required=True, help="env-step budget of the whole run")
    p.add_argument("--seed", type=int, help=f"run seed, < {TRAIN_MAX:,} (default {DEFAULTS['seed']})")
    p.add_argument("--eval-every-steps", type=int, help=f"default {DEFAULTS['eval_every_steps']:,}")
    p.add_argument("--eval-episodes", type=int, help=f"default {DEFAULTS['eval_episodes']}")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="recipe overrides (JSON values)")
    p.add_argument("--checkpoint-minutes", type=float, default=5.0, help="checkpoint interval (default 5)")
    p.add_argument("--progress-seconds", type=float, default=30.0, help="progress line interval (default 30)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--torch-threads", type=int, default=1,
                   help="torch intra-op threads of this session (default 1; compute only, not part of the "
                        "recipe: logged in sessions.log, a resumed run may change it)")
    args = p.parse_args(argv)
    if not 1 <= args.torch_threads <= (os.cpu_count() or 1):
        raise UsageError(f"--torch-threads must be in [1, {os.cpu_count() or 1}] (this machine's cores), "
                         f"got {args.torch_threads}")
    if args.total_steps <= 0:
        raise UsageError(f"--total-steps must be positive, got {args.total_steps}")
    if args.seed is not None and not 0 <= args.seed < TRAIN_MAX:
        raise UsageError(f"--seed must be in [0, {TRAIN_MAX}) (the training seed block), got {args.seed}")
    for name in ("eval_every_steps", "eval_episodes"):
        if getattr(args, name) is not None and getattr(args, name) <= 0:
            raise UsageError(f"--{name.replace('_', '-')} must be positive, got {getattr(args, name)}")
    args.overrides = parse_overrides(args.algo, args.set)
    if args.overrides.get("learning_starts", ENV_CFG.episode_steps) < ENV_CFG.episode_steps:
        raise UsageError(f"learning_starts must be at least one episode ({ENV_CFG.episode_steps} steps): "
                         "HerReplayBuffer samples finished episodes only")
    args.argv = list(sys.argv[1:] if argv is None else argv)
    return args


def parse_overrides(algo: str, items: list[str]) -> dict[str, Any]:
    """``key=value`` items (JSON values, else strings) checked against the algorithm's recipe keys."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep:
            raise UsageError(f"--set expects key=value, got {item!r}")
        if key not in RECIPES[algo]:
            raise UsageError(f"--set: unknown {algo} hyperparameter {key!r} (known: {', '.join(RECIPES[algo])})")
        try:
            out[key] = json.loads(raw)
        except json.JSONDecodeError:
            out[key] = raw
        if isinstance(RECIPES[algo][key], bool) and not isinstance(out[key], bool):
            raise UsageError(f"--set {key} takes true or false (JSON), got {raw!r}")
    return out


def versions() -> dict[str, str]:
    out = package_versions()
    for name in ("stable-baselines3", "sb3-contrib", "scipy", "statsmodels"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "absent"
    return out


def new_config(args: argparse.Namespace) -> dict[str, Any]:
    """The config.json of a new run from the arguments (defaults filled in)."""
    return {
        "learner": (f"{'sb3-contrib' if args.algo == 'tqc' else 'stable-baselines3'} {args.algo.upper()} + HerReplayBuffer"
                    + (" + goal-relative quaternion" if args.overrides.get("relative_quat") else "")),
        "algo": args.algo, "env_id": ENV_CFG.env_id, "episode_steps": ENV_CFG.episode_steps,
        "reward": "upstream sparse (Gymnasium-Robotics compute_reward)",
        "seed": DEFAULTS["seed"] if args.seed is None else args.seed,
        "hyperparameters": {**RECIPES[args.algo], **args.overrides},
        "eval_every_steps": args.eval_every_steps or DEFAULTS["eval_every_steps"],
        "eval_episodes": args.eval_episodes or DEFAULTS["eval_episodes"],
        "evaluation": {"function": "bihap_policy.evaluation.evaluate_standard_task(env='upstream')",
                       "seeds": f"{PERIODIC_EVAL_BASE} + i (periodic block)", "deterministic": True,
                       "success": "distance at the last of 100 steps below 0.1 / 0.05 rad (upstream)"},
        "train_env_seeds": "session k resets first with (seed + 10007 k) mod 1e6, then continues its RNG",
        "recipe_source": "DLR-RM/rl-baselines3-zoo hyperparams/tqc.yml FetchPush-v1/FetchSlide-v1 (batch 512)",
        "torch_threads": args.torch_threads,  # the first session's; each session's in sessions.log
        "versions": versions(), "revision": code_revision(),
        "created_utc": _utc(), "command": [PROG, *args.argv],
    }


def check_config(saved: dict[str, Any], args: argparse.Namespace) -> None:
    """Raise :class:`UsageError` when a given argument disagrees with the run's ``config.json``."""
    given = {"algo": args.algo, "seed": args.seed, "eval_every_steps": args.eval_every_steps,
             "eval_episodes": args.eval_episodes}
    diffs = [f"--{k.replace('_', '-')} {v} (run has {saved.get(k)})" for k, v in given.items()
             if v is not None and saved.get(k) != v]
    if not diffs:
        hp = saved.get("hyperparameters", {})
        # a key the run's config predates has the recipe's default (e.g. relative_quat: false)
        default = RECIPES.get(saved.get("algo", args.algo), {})
        diffs += [f"--set {k}={json.dumps(v)} (run has {json.dumps(hp.get(k, default.get(k)))})"
                  for k, v in args.overrides.items() if hp.get(k, default.get(k)) != v]
    diffs += [f"{k} (config.json: {saved.get(k)!r}, this script: {v!r})"
              for k, v in (("env_id", ENV_CFG.env_id), ("episode_steps", ENV_CFG.episode_steps))
              if saved.get(k) != v]
    if diffs:
        raise UsageError(f"{args.run_dir}/config.json disagrees: {'; '.join(diffs)}")


def _utc() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def _fsync_replace(tmp: Path, path: Path) -> None:
    fd = os.open(tmp, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)


def atomic_write(path: Path, write) -> None:
    """``write(binary file)`` into ``path.tmp``, fsync, rename over ``path``."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        write(f)
    _fsync_replace(tmp, path)


def atomic_text(path: Path, text: str) -> None:
    atomic_write(path, lambda f: f.write(text.encode()))


def train_freq(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


def policy_kwargs(hp: dict[str, Any]) -> dict[str, Any]:
    """The networks' shape; ``relative_quat`` (runs from session 19 on that ask for it; older
    configs lack the key: False) adds the goal-relative quaternion to both networks' inputs."""
    kw: dict[str, Any] = {"net_arch": list(hp["net_arch"]), "n_critics": hp["n_critics"]}
    if hp.get("relative_quat", False):
        from bihap_policy.sb3_inputs import GoalRelativeExtractor  # noqa: PLC0415 - only runs that ask

        kw["features_extractor_class"] = GoalRelativeExtractor
    return kw


def build_model(cfg: dict[str, Any], env) -> TQC | TD3:
    hp = cfg["hyperparameters"]
    common = {"learning_rate": hp["learning_rate"], "buffer_size": hp["buffer_size"], "batch_size": hp["batch_size"],
              "gamma": hp["gamma"], "tau": hp["tau"], "learning_starts": hp["learning_starts"],
              "train_freq": train_freq(hp["train_freq"]), "gradient_steps": hp["gradient_steps"],
              "replay_buffer_class": HerReplayBuffer,
              "replay_buffer_kwargs": {"n_sampled_goal": hp["n_sampled_goal"],
                                       "goal_selection_strategy": hp["goal_selection_strategy"]},
              "seed": cfg["seed"], "device": "cpu", "verbose": 0}
    if cfg["algo"] == "tqc":
        return TQC("MultiInputPolicy", env, ent_coef=hp["ent_coef"],
                   top_quantiles_to_drop_per_net=hp["top_quantiles_to_drop_per_net"],
                   policy_kwargs={**policy_kwargs(hp), "n_quantiles": hp["n_quantiles"]}, **common)
    n = env.action_space.shape[0]
    return TD3("MultiInputPolicy", env, policy_delay=hp["policy_delay"], target_policy_noise=hp["target_policy_noise"],
               target_noise_clip=hp["target_noise_clip"],
               action_noise=NormalActionNoise(np.zeros(n), hp["action_noise_std"] * np.ones(n)),
               policy_kwargs=policy_kwargs(hp), **common)


def session_seed(seed: int, session: int) -> int:
    """Reset seed of the training env in session ``session`` (0 = the first): in the training block."""
    return (seed + 10_007 * session) % TRAIN_MAX


def policy_fn(model):
    """``(obs (N, 61), goal (N, 7)) -> actions (N, 20)``: the deterministic actor, for evaluate_standard_task."""

    def act(obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        o = {"observation": obs, "achieved_goal": obs[..., ACHIEVED_GOAL], "desired_goal": goal}
        a, _ = model.predict(o, deterministic=True)
        return np.asarray(a, dtype=np.float64)

    return act


def read_rows(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(path.open())) if path.exists() else []


def trim_metrics(path: Path, env_steps: int) -> None:
    """Drop rows written after the checkpoint being resumed (they will be measured again)."""
    rows = read_rows(path)
    keep = [r for r in rows if int(float(r["env_steps"])) <= env_steps]
    if len(keep) != len(rows):
        text = io.StringIO()
        w = csv.DictWriter(text, fieldnames=CSV_FIELDS, extrasaction="ignore")
        w.writeheader()
        w.writerows(keep)
        atomic_text(path, text.getvalue())


class Session(BaseCallback):
    """Periodic evaluation, checkpoints, progress lines and the stop request, hooked into ``learn``.

    Evaluations and timed checkpoints happen in ``_on_rollout_end`` at an episode end (the step's
    transition is stored by then); a stop request is honoured in ``_on_step`` (``learn`` returns
    before that step's transition is stored; the caller checkpoints).
    """

    def __init__(self, run_dir: Path, cfg: dict, state: dict, total: int, args: argparse.Namespace,
                 stop_at: int | None = None) -> None:
        super().__init__(verbose=0)
        self.run_dir, self.cfg, self.state, self.total, self.args = run_dir, cfg, state, total, args
        self.stop_at = stop_at
        self.stopped = False
        self.t0 = time.monotonic()
        self.wall0 = float(state["wall_time_s"])
        self.last_ckpt = self.t0
        self.ckpt_steps = int(state["env_steps"]) if "checkpoint_utc" in state else -1
        self.last_progress = (self.t0, int(state["env_steps"]))
        self.last_eval = (self.wall0, int(state["env_steps"]), int(state["updates"]))
        self.losses: dict[str, deque] = {k: deque(maxlen=200) for k in ("critic_loss", "actor_loss", "ent_coef")}

    # -- counters
    def wall_time(self) -> float:
        return self.wall0 + time.monotonic() - self.t0

    def sync_state(self) -> dict:
        self.state.update(env_steps=int(self.model.num_timesteps), episodes=int(self.model._episode_num),
                          updates=int(self.model._n_updates), wall_time_s=round(self.wall_time(), 1))
        return self.state

    def checkpoint(self) -> None:
        save_checkpoint(self.model, self.run_dir, self.sync_state())
        self.last_ckpt = time.monotonic()
        self.ckpt_steps = int(self.model.num_timesteps)

    # -- hooks
    def _on_step(self) -> bool:
        if STOP.is_set() or (self.stop_at is not None and self.num_timesteps >= self.stop_at):
            self.stopped = True
            return False
        now = time.monotonic()
        if not self.args.quiet and now - self.last_progress[0] >= self.args.progress_seconds:
            t, s = self.last_progress
            rate = (self.num_timesteps - s) / max(now - t, 1e-9)
            eta = (self.total - self.num_timesteps) / rate if rate > 0 else float("inf")
            succ = np.mean(self.model.ep_success_buffer) if self.model.ep_success_buffer else float("nan")
            print(f"[{PROG}] {self.num_timesteps:,}/{self.total:,} env steps, {rate:.2f} steps/s, "
                  f"ETA {_duration(eta)}, updates {self.model._n_updates:,}, train success {succ:.2f}", flush=True)
            self.last_progress = (now, self.num_timesteps)
        return True

    def _on_rollout_end(self) -> None:
        values = self.model.logger.name_to_value
        for k in self.losses:
            if f"train/{k}" in values:
                self.losses[k].append(float(values[f"train/{k}"]))
        if not bool(np.asarray(self.locals.get("dones", [False]))[0]):
            return
        if self.num_timesteps >= self.state["next_eval_at"]:
            self.evaluate()
            self.checkpoint()
        elif time.monotonic() - self.last_ckpt >= 60.0 * self.args.checkpoint_minutes:
            self.checkpoint()

    def evaluate(self) -> None:
        t = time.monotonic()
        stats = evaluate_standard_task(policy_fn(self.model), "upstream", self.cfg["eval_episodes"],
                                       PERIODIC_EVAL_BASE, n_envs=min(4, self.cfg["eval_episodes"]))
        eval_s = time.monotonic() - t
        st = self.sync_state()
        w0, s0, u0 = self.last_eval
        dt = max(st["wall_time_s"] - w0, 1e-9)
        succ = self.model.ep_success_buffer
        row = {"env_steps": st["env_steps"], "episodes": st["episodes"], "updates": st["updates"],
               "wall_time_s": st["wall_time_s"], "success_rate_0.1": stats["success_rate_0.1"],
               "success_rate_0.05": stats["success_rate_0.05"], "final_distance_mean": stats["final_distance_mean"],
               "train_success": float(np.mean(succ)) if succ else 0.0,
               "steps_per_s": round((st["env_steps"] - s0) / dt, 3), "updates_per_s": round((st["updates"] - u0) / dt, 3),
               "drop_rate": stats["drop_rate"], "hold_fraction": stats["hold_fraction"], "eval_s": round(eval_s, 1)}
        for k, v in self.losses.items():
            row[k] = float(np.mean(v)) if v else float("nan")
        append_metrics_row(self.run_dir / "metrics.csv", CSV_FIELDS, row)
        self.last_eval = (st["wall_time_s"], st["env_steps"], st["updates"])
        every = self.cfg["eval_every_steps"]
        self.state["next_eval_at"] = (st["env_steps"] // every + 1) * every
        score = (stats["success_rate_0.05"], stats["success_rate_0.1"])
        better = score > tuple(self.state["best"]["score"]) if self.state.get("best") else True
        if better:
            atomic_write(self.run_dir / "best.zip", self.model.save)
            self.state["best"] = {"score": list(score), "env_steps": st["env_steps"], "utc": _utc()}
        lo, hi = stats["success_rate_0.05_ci95"]
        print(f"[{PROG}] eval @ {st['env_steps']:,} env steps ({_duration(st['wall_time_s'])}): success "
              f"{stats['success_rate_0.1']:.2f} at 0.1 rad, {stats['success_rate_0.05']:.2f} [{lo:.2f}, {hi:.2f}] "
              f"at 0.05 rad, final distance {stats['final_distance_mean']:.2f} rad, drops {stats['drop_rate']:.2f} "
              f"({stats['episodes']} episodes, seeds {stats['seed_first']:,}-{stats['seed_last']:,}, {eval_s:.0f} s)"
              f"{'  -> best.zip' if better else ''}", flush=True)


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    return f"{seconds / 3600:.1f} h" if seconds >= 5400 else f"{seconds / 60:.1f} min"


def save_checkpoint(model, run_dir: Path, state: dict) -> None:
    """Replay buffer, model and counters, each atomically (counters last: they name the checkpoint)."""
    atomic_write(run_dir / "replay_buffer.pkl", model.save_replay_buffer)
    atomic_write(run_dir / "last.zip", model.save)
    state = {**state, "checkpoint_utc": _utc()}
    atomic_text(run_dir / "state.json", json.dumps(state, indent=2) + "\n")


def load_run(run_dir: Path, cfg: dict, env, state: dict) -> tuple[Any, str]:
    """The checkpointed model with its replay buffer; returns (model, buffer note for sessions.log).

    Without the buffer file it starts empty and records where (``state["buffer_since"]``), so
    that the buffer saved at the next stop, partial, is accepted by the resume after it."""
    cls = TQC if cfg["algo"] == "tqc" else TD3
    with open(run_dir / "last.zip", "rb") as f:
        model = cls.load(f, env=env, device="cpu")
    if model.num_timesteps != state["env_steps"]:
        raise RuntimeError(f"{run_dir}: last.zip has {model.num_timesteps} env steps, state.json "
                           f"{state['env_steps']} (an interrupted checkpoint?)")
    learning_starts = cfg["hyperparameters"]["learning_starts"]
    buffer = run_dir / "replay_buffer.pkl"
    if buffer.exists():
        with open(buffer, "rb") as f, warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            model.load_replay_buffer(f)  # ends an episode cut by a stop request there (SB3 warns)
        cut = any("truncated" in str(w.message) for w in caught)
        stored = model.replay_buffer.size()
        # the buffer holds the transitions since it last started empty (a new run: 0; a resume
        # without the buffer file: that resume's env steps, state["buffer_since"])
        since = int(state.get("buffer_since", 0))
        if stored != min(state["env_steps"] - since, cfg["hyperparameters"]["buffer_size"]):
            raise RuntimeError(f"{buffer}: {stored} transitions for the {state['env_steps'] - since} env steps "
                               f"since the buffer started at {since}")
        model.learning_starts = learning_starts
        return model, f"restored ({stored} transitions{', its interrupted last episode ended there' if cut else ''})"
    # no buffer (e.g. a fresh checkout of a committed run): refill it before training again
    model.learning_starts = model.num_timesteps + learning_starts
    state["buffer_since"] = int(state["env_steps"])
    return model, f"missing: empty buffer, {learning_starts} random steps before training resumes"


def log_session(run_dir: Path, state: dict, total: int, note: str, torch_threads: int = 1) -> None:
    line = {"env_steps": int(state["env_steps"]), **code_revision(), "utc": _utc(), "session": state["sessions"],
            "total_steps": total, "replay_buffer": note, "learner": PROG, "torch_threads": torch_threads}
    with open(run_dir / "sessions.log", "a") as f:
        f.write(json.dumps(line) + "\n")


def _handle_signal(signum, _frame) -> None:
    if STOP.is_set():  # second signal: stop now, the previous checkpoint stays
        raise KeyboardInterrupt
    STOP.set()
    print(f"[{PROG}] {signal.Signals(signum).name}: checkpoint and stop at the next env step", flush=True)


def train(args: argparse.Namespace, *, stop_at: int | None = None) -> int:
    """Start or resume the run of ``args``; returns the exit code (0 done, 130 stopped)."""
    run_dir: Path = args.run_dir
    cfg_path, state_path = run_dir / "config.json", run_dir / "state.json"
    if cfg_path.exists():
        cfg = json.loads(cfg_path.read_text())
        check_config(cfg, args)
    else:
        cfg = new_config(args)
    resume = (run_dir / "last.zip").exists()
    if resume and not state_path.exists():
        raise UsageError(f"{run_dir} has last.zip but no state.json (its counters): restore it, or use a new run dir")
    if not resume and not cfg_path.exists():
        run_dir.mkdir(parents=True, exist_ok=True)
        atomic_text(cfg_path, json.dumps(cfg, indent=2) + "\n")
    torch.set_num_threads(args.torch_threads)
    env = make_env(ENV_CFG)  # HandManipulateBlockRotateZ-v1, max_episode_steps=100, upstream reward and goals
    if resume:
        state = json.loads(state_path.read_text())
        state["sessions"] += 1
        model, note = load_run(run_dir, cfg, env, state)
        trim_metrics(run_dir / "metrics.csv", state["env_steps"])
    else:
        state = {"env_steps": 0, "episodes": 0, "updates": 0, "wall_time_s": 0.0, "sessions": 0,
                 "next_eval_at": cfg["eval_every_steps"], "best": None}
        model, note = build_model(cfg, env), "new"
        trim_metrics(run_dir / "metrics.csv", 0)
    model.set_random_seed(session_seed(cfg["seed"], state["sessions"]))
    log_session(run_dir, state, args.total_steps, note, args.torch_threads)
    print(f"[{PROG}] {'resumed' if resume else 'new run'} {run_dir}: {cfg['algo']} on {cfg['env_id']}, "
          f"{state['env_steps']:,} of {args.total_steps:,} env steps, {state['wall_time_s']:.0f} s so far; "
          f"replay buffer {note}", flush=True)
    remaining = args.total_steps - state["env_steps"]
    if remaining <= 0:
        print(f"[{PROG}] nothing to do: the run has {state['env_steps']:,} env steps", flush=True)
        return 0
    cb = Session(run_dir, cfg, state, args.total_steps, args, stop_at)
    STOP.clear()
    old = {s: signal.signal(s, _handle_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        model.learn(total_timesteps=remaining, callback=cb, log_interval=None, reset_num_timesteps=False)
        if cb.stopped:
            # learn returned before storing the last step's transition: it is not counted
            model.num_timesteps -= 1
        if cb.ckpt_steps != model.num_timesteps:  # not already taken right after a final evaluation
            cb.checkpoint()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        env.close()
    st = cb.state
    print(json.dumps({"env_steps": st["env_steps"], "updates": st["updates"], "wall_time_s": st["wall_time_s"],
                      "stopped": cb.stopped, "best": st.get("best")}), flush=True)
    return 130 if cb.stopped else 0


def main(argv: list[str] | None = None) -> int:
    try:
        args = parse_args(argv)
        return train(args)
    except UsageError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: stopped by a second signal; the previous checkpoint stands", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
