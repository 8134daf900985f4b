"""Plot ``policy eval --json`` (or ``eval_sb3.py --json``) results by required rotation, side by side.

    ./bihap python bihap_policy/scripts/plot_by_rotation.py \
        shipped=bihap_policy/doc/shipped_by_rotation_62b637b.json \
        tqc=bihap_policy/doc/tqc533k_by_rotation_6dcc5e8.json --out bihap_policy/doc/by_rotation.png

Each argument is ``LABEL=PATH``; the files must share their rotation bins (the same seeds make the
same bins). Three panels: success at 0.1 rad, at 0.05 rad and drops, each bar with its 95 % Wilson
interval, each bin with its episode count.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from bihap_policy.plots import plot_by_required_rotation


def load(specs: list[str]) -> list[tuple[str, dict]]:
    """``LABEL=PATH`` specs -> (label, evaluation) pairs; a bad spec or file is a ``ValueError``."""
    out = []
    for spec in specs:
        label, sep, path = spec.partition("=")
        if not sep or not label or not path:
            raise ValueError(f"expected LABEL=PATH, got {spec!r}")
        try:
            ev = json.loads(Path(path).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"cannot read {path}: {exc}") from exc
        if "by_required_rotation" not in ev:
            raise ValueError(f"{path} has no by_required_rotation (made before session 17?)")
        out.append((label, ev))
    edges = {tuple((b["initial_distance_lo"], b["initial_distance_hi"]) for b in ev["by_required_rotation"])
             for _, ev in out}
    if len(edges) > 1:
        raise ValueError("the evaluations use different rotation bins")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("evaluations", nargs="+", metavar="LABEL=PATH")
    p.add_argument("--out", type=Path, required=True, help="PNG to write")
    args = p.parse_args(argv)
    try:
        evaluations = load(args.evaluations)
    except ValueError as exc:
        print(f"plot_by_rotation: {exc}", file=sys.stderr)
        return 2
    plot_by_required_rotation(evaluations, args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
