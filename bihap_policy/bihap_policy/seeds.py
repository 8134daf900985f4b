"""Disjoint seed blocks: training, periodic evaluation, checkpoint selection, reports.

A number we report is measured once, on the *report* block, after every choice was made on
the others; periodic evaluations (learning curves, ``best.pt``) never see the selection or
report blocks, and selection never sees the report block. Environment reset seeds of training
rollouts are derived from the run's master seed and stay below :data:`TRAIN_MAX`.

| block | seeds | used by |
|---|---|---|
| training | < 1,000,000 | rollout workers' env resets |
| periodic | 1,000,000 + 10,000 * worker + i | ``train`` (metrics.csv, best.pt) |
| selection | 3,000,000 + i | ``policy select`` / ``ship`` (choose the checkpoint) |
| selection, tracking | 3,500,000 + 1000 row + test | ``policy select --tracking-tests`` (its tracking term) |
| report | 7,000,000 + i | ``policy eval`` default, README / report numbers |
"""
from __future__ import annotations

TRAIN_MAX = 1_000_000
PERIODIC_EVAL_BASE = 1_000_000
SELECTION_BASE = 3_000_000
#: First seed of ``policy select``'s tracking tests (inside the selection block, above its episodes;
#: the reported tracking tables use 2,000,000 + 1000 row + test, ``bihap_eval``'s DEFAULT_SEED).
SELECTION_TRACKING_BASE = SELECTION_BASE + 500_000
REPORT_BASE = 7_000_000
#: Seeds per block (a block spans [base, base + BLOCK_SIZE)).
BLOCK_SIZE = 1_000_000

BLOCKS = {"periodic": PERIODIC_EVAL_BASE, "selection": SELECTION_BASE, "report": REPORT_BASE}


def block_of(seed: int) -> str:
    """Name of the block ``seed`` lies in (``training`` below 10^6, ``other`` outside all)."""
    if seed < TRAIN_MAX:
        return "training"
    for name, base in BLOCKS.items():
        if base <= seed < base + BLOCK_SIZE:
            return name
    return "other"
