"""DDPG + HER trainer: ``./bihap train --run-dir DIR [--total-steps N] [--set key=value ...]``.

Asynchronous actor-learner on CPU: ``n_workers`` rollout processes step the environments
(:mod:`bihap_policy.rollout`) while this process trains on HER batches at a fixed
update-to-data ratio. Every ``checkpoint_minutes`` the full state (networks, optimisers,
normaliser, counters, RNG states, config, evaluation history) goes to ``DIR/last.pt``; the best
periodic evaluation so far goes to ``DIR/best.pt``. Re-running the same command resumes from
``DIR/last.pt`` (the replay buffer is not saved: it refills from the resumed policy).
Metrics go to ``DIR/metrics.csv`` and ``DIR/progress.png`` (success vs env steps and wall time).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import multiprocessing as mp
import queue
import signal
import sys
import time
from pathlib import Path

import numpy as np
import torch

from bihap_policy.agent import DDPGAgent
from bihap_policy.checkpoint import (
    CONFIG_CHANGES_FILE,
    append_metrics_row,
    atomic_save,
    log_session,
    package_versions,
    restore_rng_states,
    rng_states,
)
from bihap_policy.config import TrainConfig
from bihap_policy.her import HerReplayBuffer, RewardFn
from bihap_policy.plots import source_in_all
from bihap_policy.rollout import cube_dropped, worker_main
from bihap_sim.reward import RewardSpec, compute_reward

CSV_FIELDS = ["env_steps", "episodes", "updates", "wall_time_s", "success_rate_0.1", "success_rate_0.05",
              "final_distance_mean", "train_success", "critic_loss", "actor_loss", "q_mean", "steps_per_s",
              "updates_per_s"]


def training_reward(spec: RewardSpec, drop_penalty: float = 0.0) -> tuple[RewardFn, tuple[float, float]]:
    """The learner's batch reward ``(achieved_goal, desired_goal) -> reward`` and its (min, max) per step.

    The env's reward (``spec``), minus ``drop_penalty`` where
    :func:`bihap_policy.rollout.cube_dropped`: the transition ended with the cube off the palm.
    The penalty depends on the achieved goal only, so a relabelled goal keeps it.
    """
    if drop_penalty < 0.0 or not np.isfinite(drop_penalty):
        raise ValueError(f"drop_penalty must be a finite value >= 0, got {drop_penalty}")
    lo, hi = spec.reward_range

    def reward(ag: np.ndarray, g: np.ndarray) -> np.ndarray:
        r = compute_reward(ag, g, spec)
        if drop_penalty:
            r = r - drop_penalty * cube_dropped(ag)
        return r

    return reward, (lo - drop_penalty, hi)


class Trainer:
    """Owns the learner state and the worker processes of one run directory."""

    def __init__(self, run_dir: Path, cfg: TrainConfig, *, quiet: bool = False) -> None:
        self.run_dir = run_dir
        run_dir.mkdir(parents=True, exist_ok=True)
        self.cfg = cfg
        self.quiet = quiet
        spec = RewardSpec(cfg.reward_type, cfg.success_threshold, cfg.goal_distance)
        reward_fn, (lo, hi) = training_reward(spec, cfg.drop_penalty)
        self.agent = DDPGAgent(cfg, (lo / (1.0 - cfg.gamma), hi / (1.0 - cfg.gamma)))
        self.buffer = HerReplayBuffer(cfg.buffer_episodes, cfg.episode_steps, 61, 7, 20, cfg.replay_k,
                                      reward_fn, next_share=cfg.next_share)
        self.counters = {"env_steps": 0, "episodes": 0, "wall_time_s": 0.0, "resumes": 0}
        self.evals: list[dict] = []
        self.best_score = -1.0
        self.rng = np.random.default_rng(cfg.seed)
        self._recent_success: list[float] = []
        self._losses: dict[str, list[float]] = {"critic_loss": [], "actor_loss": [], "q_mean": []}

    # ------------------------------------------------------------ persistence
    def state(self) -> dict:
        return {"format": "bihap-train-v1", "config": self.cfg.to_dict(), "agent": self.agent.state_dict(),
                "counters": dict(self.counters, updates=self.agent.updates), "evals": self.evals,
                "best_score": self.best_score, "rng": rng_states(), "trainer_rng": self.rng.bit_generator.state,
                "versions": package_versions()}

    def load(self, path: Path) -> None:
        d = torch.load(path, map_location="cpu", weights_only=False)
        self.agent.load_state_dict(d["agent"])
        self.counters.update({k: v for k, v in d["counters"].items() if k != "updates"})
        self.evals, self.best_score = d["evals"], d["best_score"]
        restore_rng_states(d["rng"])
        self.rng.bit_generator.state = d["trainer_rng"]

    def warm_start(self, path: Path) -> None:
        """Start a new run's networks, optimisers and normaliser from checkpoint ``path``.

        The input normaliser keeps its statistics but takes this run's ``canonical_quats``;
        counters, evaluations and the replay buffer start empty (this run's own curve).
        """
        d = torch.load(path, map_location="cpu", weights_only=False)
        if "agent" not in d:
            raise ValueError(f"{path} is not a training checkpoint (no 'agent' state)")
        self.agent.load_state_dict(d["agent"])
        self.agent.updates = 0
        self.agent.inputs.canonical_quats = self.cfg.canonical_quats

    def checkpoint(self, name: str = "last.pt") -> None:
        atomic_save(self.state(), self.run_dir / name)

    # ------------------------------------------------------------------ run
    def run(self, total_steps: int) -> dict:
        cfg = self.cfg
        torch.set_num_threads(cfg.torch_threads)
        self._session_start = (self.counters["env_steps"], self.agent.updates)
        ctx = mp.get_context("spawn")
        weights_qs = [ctx.Queue(maxsize=4) for _ in range(cfg.n_workers)]
        out_q = ctx.Queue(maxsize=64)
        stop = ctx.Event()
        resume = self.counters["resumes"]
        workers = [ctx.Process(target=_worker_entry, daemon=True,
                               args=(w, cfg.to_dict(), cfg.seed * 7919 + 104729 * resume + w,
                                     weights_qs[w], out_q, stop)) for w in range(cfg.n_workers)]
        for p in workers:
            p.start()
        self._send_weights(weights_qs, force=True)
        start_wall = time.time() - self.counters["wall_time_s"]
        last_ckpt = time.time()
        bar = _progress(total_steps, self.counters["env_steps"], self.quiet)
        interrupted = False
        old_handler = signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
        try:
            while self.counters["env_steps"] < total_steps:
                can_update = (self.buffer.size >= cfg.warmup_episodes
                              and self.agent.updates < self._update_budget())
                if not can_update:
                    self._send_weights(weights_qs)  # refresh the workers' allowance before waiting
                self._drain(out_q, block=not can_update, bar=bar)
                if can_update:
                    for _ in range(10):
                        b = self.buffer.sample(cfg.batch_size, self.rng)
                        for k, v in self.agent.update(b).items():
                            self._losses[k].append(v)
                    if self.agent.updates % cfg.sync_every_updates < 10:
                        self._send_weights(weights_qs)
                self.counters["wall_time_s"] = time.time() - start_wall
                if time.time() - last_ckpt > 60 * cfg.checkpoint_minutes:
                    self.checkpoint()
                    last_ckpt = time.time()
        except KeyboardInterrupt:
            interrupted = True
        finally:
            signal.signal(signal.SIGTERM, old_handler)
            stop.set()
            self.counters["wall_time_s"] = time.time() - start_wall
            self.counters["resumes"] += 1
            self.checkpoint()
            for p in workers:
                p.join(timeout=10)
                if p.is_alive():
                    p.terminate()
            # A weights message the stopped workers never read would keep this process's queue
            # feeder thread blocked on a full pipe, and the interpreter would wait for it at exit.
            for q in [*weights_qs, out_q]:
                q.cancel_join_thread()
                q.close()
            if bar is not None:
                bar.close()
        self._plot()
        return {"interrupted": interrupted, **self.counters, "updates": self.agent.updates,
                "best_score": self.best_score}

    # -------------------------------------------------------------- helpers
    def _update_budget(self) -> float:
        """Updates allowed so far this session: ``updates_per_step`` x env steps collected."""
        steps0, updates0 = self._session_start
        return updates0 + self.cfg.updates_per_step * (self.counters["env_steps"] - steps0)

    def _allowed_total_steps(self) -> float:
        """Env steps the learner accepts so far, to keep ``updates_per_step`` (plus warm-up slack)."""
        cfg = self.cfg
        steps0, updates0 = self._session_start
        slack = max(cfg.warmup_episodes * cfg.episode_steps, 2 * cfg.n_envs * cfg.episode_steps * cfg.n_workers)
        return steps0 + (self.agent.updates - updates0) / cfg.updates_per_step + slack

    def _send_weights(self, weights_qs, force: bool = False) -> None:
        allowed = self._allowed_total_steps() - self.counters["env_steps"]
        payload = self.agent.actor_payload()
        for q in weights_qs:
            msg = {"payload": payload, "allowed_steps": allowed / len(weights_qs)}
            try:
                if force:
                    q.put(msg, timeout=30)
                else:
                    q.put_nowait(msg)
            except queue.Full:
                pass

    def _drain(self, out_q, block: bool, bar) -> None:
        first = True
        while True:
            try:
                item = out_q.get(timeout=60) if (block and first) else out_q.get_nowait()
            except queue.Empty:
                if block and first:
                    raise RuntimeError("no episode from the rollout workers for 60 s") from None
                return
            first = False
            kind = item[0]
            if kind == "episode":
                ep, info = item[1], item[2]
                self.buffer.add(ep)
                o, g = self.buffer.relabelled(ep, self.rng)
                self.agent.inputs.update(o, g)
                self.counters["env_steps"] += ep.length
                self.counters["episodes"] += 1
                self._recent_success = (self._recent_success + [info["is_success"]])[-100:]
                if bar is not None:
                    bar.update(ep.length)
            elif kind == "eval":
                self._record_eval(item[1], bar)
            elif kind == "error":
                raise RuntimeError(f"rollout worker failed:\n{item[1]}")

    def _eval_rates(self) -> tuple[float, float]:
        """(env steps/s, updates/s) since the previous evaluation row (the run's start for the
        first), wall time included: the rollout worker's evaluation episodes, which collect no
        training steps, count in the interval they end, so the rates are the run's own average."""
        prev = self.evals[-1] if self.evals else {"env_steps": 0, "updates": 0, "wall_time_s": 0.0}
        dt = round(self.counters["wall_time_s"], 1) - float(prev["wall_time_s"])  # the rows' own wall times
        if dt <= 0:
            return float("nan"), float("nan")
        return ((self.counters["env_steps"] - int(prev["env_steps"])) / dt,
                (self.agent.updates - int(prev["updates"])) / dt)

    def _record_eval(self, stats: dict, bar) -> None:
        rates = self._eval_rates()
        row = {"env_steps": self.counters["env_steps"], "episodes": self.counters["episodes"],
               "updates": self.agent.updates, "wall_time_s": round(self.counters["wall_time_s"], 1),
               "success_rate_0.1": stats["success_rate_0.1"], "success_rate_0.05": stats["success_rate_0.05"],
               "final_distance_mean": stats["final_distance_mean"],
               "train_success": float(np.mean(self._recent_success)) if self._recent_success else 0.0,
               "steps_per_s": rates[0], "updates_per_s": rates[1]}
        for k, v in self._losses.items():
            row[k] = float(np.mean(v[-200:])) if v else float("nan")
        self.evals.append(row)
        append_metrics_row(self.run_dir / "metrics.csv", CSV_FIELDS, row)
        # best = mean of the last 3 evaluations (20 episodes each is noisy)
        recent = self.evals[-3:]
        score = float(np.mean([r["success_rate_0.05"] + r["success_rate_0.1"] for r in recent])) / 2
        if len(recent) == 3 and score > self.best_score:
            self.best_score = score
            self.checkpoint("best.pt")
        if bar is not None:
            bar.set_postfix({"succ0.1": f"{row['success_rate_0.1']:.2f}", "succ0.05": f"{row['success_rate_0.05']:.2f}",
                             "upd": self.agent.updates})
        if len(self.evals) % 5 == 0:
            self._plot()

    def _plot(self) -> None:
        if not self.evals:
            return
        try:
            from bihap_policy.plots import plot_learning_curve  # noqa: PLC0415 - lazy: matplotlib; a missing plot backend must not stop training

            plot_learning_curve(self.run_dir / "metrics.csv", self.run_dir / "progress.png")
        except Exception as exc:  # noqa: BLE001 - a plot must never stop training
            print(f"[train] plot failed: {exc}", file=sys.stderr)


def describe_init_source(path: Path) -> dict:
    """Provenance of a warm-start checkpoint: path, sha256, env steps, updates, wall time (s) and
    its config's recipe."""

    if not path.is_file():
        raise SystemExit(f"bihap train: init_from={path} does not exist")
    d = torch.load(path, map_location="cpu", weights_only=False)
    counters = d.get("counters", {})
    src = TrainConfig.from_dict(d["config"]) if "config" in d else None
    parent = (d.get("config") or {}).get("extra", {}).get("init_from")  # the source's own warm start
    offset = source_in_all(parent) if parent else (0, 0.0)
    return {"path": str(path), "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
            "env_steps": int(counters.get("env_steps", 0)), "updates": int(counters.get("updates", 0)),
            "wall_time_s": float(counters.get("wall_time_s", 0.0)),
            "source_offset": {"env_steps": offset[0], "wall_time_s": offset[1]},
            "source_env_id": src.env_id if src else None,
            "source_goal_distance": src.goal_distance if src else None,
            "source_canonical_quats": src.canonical_quats if src else None}


def _worker_entry(*args) -> None:
    worker_main(*args)


def _progress(total: int, initial: int, quiet: bool):
    if quiet:
        return None
    from tqdm import tqdm  # noqa: PLC0415 - lazy: only progress bars need tqdm

    return tqdm(total=total, initial=initial, unit="step", unit_scale=True, dynamic_ncols=True, desc="train")


def cpu_has_native_bf16(cpuinfo: str | None = None) -> bool | None:
    """Whether this CPU multiplies bf16 in hardware (AVX512-BF16 or AMX-BF16 in ``/proc/cpuinfo``'s
    flags); None when that cannot be read (not Linux)."""
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text()
        except OSError:
            return None
    flags = {f for line in cpuinfo.splitlines() if line.startswith("flags") for f in line.split(":", 1)[-1].split()}
    return bool(flags & {"avx512_bf16", "amx_bf16"})


BF16_WARNING = ("[train] warning: amp_bf16=true on a CPU without AVX512-BF16 or AMX-BF16: bf16 matmuls are "
                "emulated there (an AVX2 EPYC ran this trainer at 6-8 env steps/s in bf16, ~200-450 in fp32); "
                "resume with --set amp_bf16=false (logged in overrides.log)")


def _log_overrides(run_dir: Path, counters: dict, assignments: list[str], cfg: TrainConfig) -> None:
    """Append a resume-time config change to ``DIR/overrides.log`` and refresh ``DIR/config.json``.

    A run's checkpoints hold the config in force when they were written; this log says from which
    env step each change applied, so a learning curve with a change in it can be read honestly.
    """
    line = {"env_steps": counters["env_steps"], "wall_time_s": round(counters["wall_time_s"], 1),
            "overrides": assignments, "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    with open(run_dir / CONFIG_CHANGES_FILE, "a") as f:
        f.write(json.dumps(line) + "\n")
    (run_dir / "config.json").write_text(json.dumps(cfg.to_dict(), indent=2))


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (``./bihap train`` and the ``train`` executable)."""
    p = argparse.ArgumentParser(prog="bihap train", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run-dir", type=Path, required=True, help="run directory (created, or resumed)")
    p.add_argument("--total-steps", type=int, help="training budget in env steps (default: config)")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="TrainConfig overrides (a new run, or a resumed one: logged in DIR/overrides.log)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    run_dir: Path = args.run_dir
    last = run_dir / "last.pt"
    if last.exists():
        saved = torch.load(last, map_location="cpu", weights_only=False)
        cfg = TrainConfig.from_dict(saved["config"])
        if args.set:
            cfg = cfg.override(args.set)
            print(f"[train] resuming {run_dir} with overrides {args.set}")
        trainer = Trainer(run_dir, cfg, quiet=args.quiet)
        trainer.load(last)
        if args.set:
            _log_overrides(run_dir, trainer.counters, args.set, cfg)
        print(f"[train] resumed {run_dir}: {trainer.counters['env_steps']} env steps, "
              f"{trainer.agent.updates} updates, {trainer.counters['wall_time_s']:.0f} s so far")
    else:
        cfg = TrainConfig().override(args.set)
        if cfg.init_from:
            cfg.extra["init_from"] = describe_init_source(Path(cfg.init_from))
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "config.json").write_text(json.dumps(cfg.to_dict(), indent=2))
        trainer = Trainer(run_dir, cfg, quiet=args.quiet)
        if cfg.init_from:
            trainer.warm_start(Path(cfg.init_from))
            print(f"[train] new run {run_dir}, warm start from {cfg.init_from} "
                  f"({cfg.extra['init_from']['env_steps']} env steps)")
        else:
            print(f"[train] new run {run_dir}")
    if cfg.amp_bf16 and cpu_has_native_bf16() is False:
        print(BF16_WARNING, file=sys.stderr, flush=True)
    total = args.total_steps or cfg.total_env_steps
    log_session(run_dir, trainer.counters["env_steps"], total)
    torch.manual_seed(cfg.seed + trainer.counters["resumes"])
    result = trainer.run(total)
    print(json.dumps(result))
    return 130 if result["interrupted"] else 0


if __name__ == "__main__":
    sys.exit(main())
