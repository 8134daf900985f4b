"""Policy inference latency: p50/p99 of one observation -> action (CPU, torch threads set).

    ./bihap python bihap_policy/scripts/bench_inference.py [--checkpoint PATH] [--n 5000] [--threads 1]

Times what the policy node does per observation: build the 61+7 inputs from message fields,
normalise, run the actor, check and clip. Target: p99 < 1 ms.
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from bihap_policy.obs_builder import build_goal, build_observation
from bihap_policy.policy import Policy


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--checkpoint")
    p.add_argument("--n", type=int, default=5000)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    import torch  # noqa: PLC0415 - lazy: torch is slow to import

    torch.set_num_threads(args.threads)

    pol = Policy.load(args.checkpoint)
    rng = np.random.default_rng(0)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    fields = [rng.normal(size=24), rng.normal(size=24), rng.normal(size=3), rng.normal(size=3),
              rng.normal(size=3), q]
    lat = []
    for i in range(args.n + 200):
        t0 = time.perf_counter()
        obs = build_observation(*fields)
        a = pol.act(obs, build_goal(obs[54:57], 0.3))
        np.clip(a, -1, 1)
        assert np.all(np.isfinite(a))
        if i >= 200:
            lat.append(time.perf_counter() - t0)
    ms = np.array(lat) * 1e3
    print(json.dumps({"n": args.n, "torch_threads": args.threads, "p50_ms": round(float(np.percentile(ms, 50)), 4),
                      "p99_ms": round(float(np.percentile(ms, 99)), 4), "max_ms": round(float(ms.max()), 4)}))


if __name__ == "__main__":
    main()
