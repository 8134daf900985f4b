"""Learner benchmark: time of one DDPG update (critic + actor) per batch size, float32 vs bfloat16.

    ./bihap python bihap_policy/scripts/bench_learner.py [--threads 1] [--n 40]

Prints ms per update and sampled transitions per second for each (batch, precision). Run it on
an idle machine: training on the other core roughly doubles the numbers.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from bihap_policy.agent import DDPGAgent
from bihap_policy.config import TrainConfig
from bihap_policy.her import Batch


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    p.add_argument("--n", type=int, default=40, help="timed updates per configuration")
    p.add_argument("--batches", type=int, nargs="+", default=[256, 1024])
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    for bs in args.batches:
        b = Batch(rng.normal(size=(bs, 61)).astype(np.float32), rng.normal(size=(bs, 7)).astype(np.float32),
                  rng.uniform(-1, 1, (bs, 20)).astype(np.float32), -rng.uniform(0, 3, bs).astype(np.float32),
                  rng.normal(size=(bs, 61)).astype(np.float32))
        for amp in (False, True):
            agent = DDPGAgent(TrainConfig(amp_bf16=amp, batch_size=bs), (-100.0, 0.0))
            agent.inputs.update(b.obs, b.g)
            for _ in range(5):
                agent.update(b)
            t0 = time.perf_counter()
            for _ in range(args.n):
                agent.update(b)
            ms = (time.perf_counter() - t0) / args.n * 1e3
            print(f"batch {bs:5d} {'bfloat16' if amp else 'float32 '}: {ms:6.2f} ms/update, "
                  f"{bs / ms * 1e3:9.0f} transitions/s ({args.threads} thread(s))", flush=True)


if __name__ == "__main__":
    main()
