"""``./bihap experiment NAME [--quick] [--out DIR] [--json] [--checkpoint PATH] [--seed S]``.

NAME is one of :data:`EXPERIMENTS`; each lives in its own module with
``run(opts) -> dict`` (the JSON result) and ``table_lines(result) -> list[str]``:

- ``policy-tracking`` (:mod:`bihap_eval.experiments.policy_tracking`): Tables I and II;
- ``device-torque`` (:mod:`bihap_eval.experiments.device_torque`): Tables IV and V;
- ``game`` (:mod:`bihap_eval.experiments.game.experiment`): Table III and the mixed-effects model
  (``--from-bags DIR``: from recorded trials, e.g. people at the operator station).

The result is written to ``DIR/<name>.json`` (default DIR ``out/experiments``), with its
provenance taken at the *start*: the command line, the git revision, whether the tree was dirty
(and the sha256 of its diff), the checkpoint with its sha256, the seed and the start and end
times, and the machine's speed before and after the run
(:func:`bihap_eval.experiments.machine.machine_reference`: the simulation core's steps/s, so a
rate measured on a slow minute of a shared machine is told apart from slow code), for
``./bihap report DIR``. A dirty tree is refused unless ``--allow-dirty`` (then the
diff hash is recorded). Paths inside the repository are written relative to it.
``--json`` prints it on stdout (progress goes to stderr). Exit code 0 on success, 1
when the experiment failed, 2 on bad options, 130 on Ctrl-C (nodes stopped, the bag
finalised).
"""
from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bihap_common.provenance import code_state, sha256_file
from bihap_eval.experiments.machine import machine_reference
from bihap_eval.graph.runner import GraphError, git_revision, sigterm_as_interrupt
from bihap_eval.workspace import workspace_root

#: experiment name -> module
EXPERIMENTS: dict[str, str] = {
    "policy-tracking": "bihap_eval.experiments.policy_tracking",
    "device-torque": "bihap_eval.experiments.device_torque",
    "game": "bihap_eval.experiments.game.experiment",
}
DEFAULT_OUT = Path("out/experiments")


@dataclass
class Options:
    """What every experiment gets."""

    name: str
    quick: bool
    out: Path
    json: bool
    checkpoint: str
    seed: int | None
    tests: int | None = None
    steps: int | None = None
    quiet: bool = False
    argv: tuple[str, ...] = ()
    in_process: bool = False
    """Run the in-process version instead of the ROS graph (labelled over_ros_graph: false)."""
    from_bags: Path | None = None
    """game: analyse the trials recorded under this folder instead of running (people or simulated operators)."""


def default_checkpoint() -> str:
    """The shipped policy's path ('' when it is missing)."""
    from bihap_policy.policy import SHIPPED_POLICY  # noqa: PLC0415 - lazy: bihap_policy imports torch

    return str(Path(SHIPPED_POLICY).resolve()) if Path(SHIPPED_POLICY).is_file() else ""


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """The command line."""
    ap = argparse.ArgumentParser(prog="bihap experiment", description=__doc__.splitlines()[0])
    ap.add_argument("name", choices=sorted(EXPERIMENTS), help="which experiment")
    ap.add_argument("--quick", action="store_true", help="reduced version (a few minutes)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    ap.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    ap.add_argument("--checkpoint", default=None,
                    help="policy checkpoint (default: the shipped policy)")
    ap.add_argument("--seed", type=int, default=None, help="base seed (default: the experiment's)")
    ap.add_argument("--tests", type=int, default=None, help="override tests (trials) per condition")
    ap.add_argument("--steps", type=int, default=None, help="override control steps per test")
    ap.add_argument("--quiet", action="store_true", help="no progress lines")
    ap.add_argument("--allow-dirty", action="store_true",
                    help="run from a tree with uncommitted changes (recorded in the provenance)")
    ap.add_argument("--in-process", action="store_true",
                    help="device-torque / game: the in-process version instead of the ROS graph (labelled as such)")
    ap.add_argument("--from-bags", type=Path, default=None, metavar="DIR",
                    help="game: Table III and the mixed model from the trials recorded under DIR (operator "
                         "station or a previous run); the report says who played, from the bags' metadata")
    return ap.parse_args(argv)


def jsonable(x: Any) -> Any:
    """Plain JSON values (NaN/inf -> None, numpy -> Python)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, Path):
        return str(x)
    if hasattr(x, "item") and not isinstance(x, (str, bytes)):
        try:
            x = x.item()
        except (TypeError, ValueError):
            return str(x)
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def provenance(opts: Options) -> dict:
    """How the numbers are produced, taken before the experiment starts."""
    state = code_state(workspace_root())
    ckpt = Path(opts.checkpoint) if opts.checkpoint else None
    return {"command": "./bihap experiment " + " ".join(opts.argv), "git_revision": git_revision(),
            "code": state, "date": time.strftime("%Y-%m-%d %H:%M:%S"), "checkpoint": opts.checkpoint,
            "checkpoint_sha256": sha256_file(ckpt) if ckpt is not None and ckpt.is_file() else None,
            "seed": opts.seed, "quick": opts.quick}


def relative_paths(x: Any, root: Path) -> Any:
    """``x`` with every string that names a path inside ``root`` made relative to it."""
    prefix = str(root).rstrip("/") + "/"
    if isinstance(x, dict):
        return {k: relative_paths(v, root) for k, v in x.items()}
    if isinstance(x, list):
        return [relative_paths(v, root) for v in x]
    if isinstance(x, str) and prefix in x:
        return x.replace(prefix, "")
    return x


def main(argv: list[str] | None = None) -> int:
    """Run one experiment; see the module docstring."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(argv)
    for opt in ("tests", "steps"):
        v = getattr(args, opt)
        if v is not None and v < 1:
            print(f"bihap experiment: --{opt} must be >= 1", file=sys.stderr)
            return 2
    ckpt = args.checkpoint if args.checkpoint is not None else default_checkpoint()
    if args.from_bags is not None and args.name != "game":
        print("bihap experiment: --from-bags is for the game experiment", file=sys.stderr)
        return 2
    if args.from_bags is not None and not args.from_bags.is_dir():
        print(f"bihap experiment: --from-bags {args.from_bags}: no such folder", file=sys.stderr)
        return 2
    if args.name in ("policy-tracking", "game") and args.from_bags is None and not (ckpt and Path(ckpt).is_file()):
        print(f"bihap experiment: no policy checkpoint at {ckpt!r} (use --checkpoint PATH)", file=sys.stderr)
        return 2
    opts = Options(args.name, args.quick, args.out.resolve(), args.json,
                   str(Path(ckpt).resolve()) if ckpt else "", args.seed, args.tests, args.steps,
                   args.quiet, tuple(argv), args.in_process,
                   args.from_bags.resolve() if args.from_bags is not None else None)
    opts.out.mkdir(parents=True, exist_ok=True)
    module = importlib.import_module(EXPERIMENTS[args.name])
    prov = provenance(opts)
    if prov["code"]["dirty"] and not args.allow_dirty:
        print("bihap experiment: the working tree has uncommitted changes; commit them so the result names "
              "the code that made it, or pass --allow-dirty (the diff's sha256 is then recorded)", file=sys.stderr)
        return 2

    machine_before = machine_reference()
    undo = sigterm_as_interrupt()
    t0 = time.monotonic()
    try:
        result = module.run(opts)
    except KeyboardInterrupt:
        print(f"bihap experiment {args.name}: interrupted (nodes stopped; bag finalised)", file=sys.stderr)
        return 130
    except (GraphError, RuntimeError) as exc:
        print(f"bihap experiment {args.name}: failed: {exc}", file=sys.stderr)
        return 1
    finally:
        undo()
    wall_s = round(time.monotonic() - t0, 1)
    result["provenance"] = {**prov, "finished": time.strftime("%Y-%m-%d %H:%M:%S"),
                            "machine": {"before": machine_before, "after": machine_reference()}}
    result["wall_s"] = wall_s
    result = relative_paths(jsonable(result), workspace_root())
    path = opts.out / f"{module.NAME.replace('-', '_')}.json"
    path.write_text(json.dumps(result, indent=1))
    if args.json:
        print(json.dumps(result))
    else:
        for line in module.table_lines(result):
            print(line)
    print(f"bihap experiment {args.name}: {result['wall_s']} s; results {path}", file=sys.stderr)
    bad = {k: v for k, v in (result.get("exit_codes") or {}).items() if v != 0}
    if bad:
        print(f"bihap experiment {args.name}: unclean node exits {bad}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
