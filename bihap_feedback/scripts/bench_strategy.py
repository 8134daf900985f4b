#!/usr/bin/env python3
"""Benchmark FeedbackStrategy.update (prints microseconds per call; no assertions).

    python bihap_feedback/scripts/bench_strategy.py [--steps N]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bihap_feedback.strategy import FeedbackStrategy  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100_000)
    args = ap.parse_args(argv)
    s = FeedbackStrategy()
    dt = 0.04
    t0 = time.perf_counter()
    for k in range(args.steps):
        t = k * dt
        s.update(t, 0.5 * math.copysign(1.0, math.sin(0.3 * t)), 0.4 * math.sin(0.3 * t - 0.2),
                 flywheel_speed=50.0 * math.sin(t))
    elapsed = time.perf_counter() - t0
    print(f"{args.steps} updates in {elapsed:.3f} s: {1e6 * elapsed / args.steps:.1f} us/update "
          f"({args.steps / elapsed:,.0f} updates/s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
