#!/usr/bin/env python3
"""Compare two folders of experiment JSON results leaf by leaf (standard library only).

    python3 tools/compare_results.py out/layout_parity/before out/layout_parity/after [--common]

``--common``: compare only the leaves both results have (a later revision that adds keys).

Numbers must be equal exactly; keys that hold wall-clock durations (TIMING_KEYS) are skipped;
differing strings are listed (descriptions naming a module that moved). Exit 0 when every
number is identical, 1 otherwise.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

TIMING_KEYS = {"run_s", "wall_s", "wall_time_s", "startup_s", "steps_per_s"}


def leaves(x, path=""):
    """(path, value) of every leaf of a JSON value."""
    if isinstance(x, dict):
        for k, v in x.items():
            if k not in TIMING_KEYS:
                yield from leaves(v, f"{path}/{k}")
    elif isinstance(x, list):
        for i, v in enumerate(x):
            yield from leaves(v, f"{path}[{i}]")
    else:
        yield path, x


def main(argv: list[str]) -> int:
    common = "--common" in argv
    argv = [a for a in argv if a != "--common"]
    a_dir, b_dir = Path(argv[0]), Path(argv[1])
    bad = 0
    for fa in sorted(a_dir.glob("*.json")):
        fb = b_dir / fa.name
        if not fb.exists():
            continue
        la, lb = dict(leaves(json.loads(fa.read_text()))), dict(leaves(json.loads(fb.read_text())))
        numbers = strings = 0
        for key in sorted(set(la) & set(lb) if common else set(la) | set(lb)):
            va, vb = la.get(key, "<missing>"), lb.get(key, "<missing>")
            if isinstance(va, str) and isinstance(vb, str):
                strings += 1
                if va != vb:
                    print(f"{fa.name}: text {key}: {va!r} -> {vb!r}")
                continue
            numbers += 1
            if va != vb or type(va) is not type(vb):
                bad += 1
                print(f"{fa.name}: DIFFERENT {key}: {va!r} -> {vb!r}")
        print(f"{fa.name}: {numbers} numeric/boolean leaves compared, {strings} text leaves")
    print("identical numbers" if not bad else f"{bad} numbers differ")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
