"""``./bihap record``: record topics to an MCAP rosbag2 (runs the ``recorder`` node in-process).

    ./bihap record [-o BAG] [PATTERN ...] [--flush-period S] [--poll-period S]
    ./bihap record --reindex BAG        # complete a bag left by a crash (SIGKILL)

PATTERNs select topics (``*`` within a name segment, ``**`` across segments);
default ``/bihap/** /diagnostics /clock``. Ctrl-C (SIGINT) or SIGTERM finalises
the bag; an existing ``BAG`` is never overwritten.
"""

from __future__ import annotations

import argparse
import math
import sys

from bihap_eval.bags import recorder as recorder_node
from bihap_eval.bags.ros_io import split_ros_args
from bihap_eval.bags.storage import BagError, reindex

__all__ = ['main']


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``./bihap record``; returns the exit code."""
    argv, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(
        prog='bihap record',
        description='record topics to an MCAP rosbag2 (metadata v9), crash-tolerant; Ctrl-C finalises')
    ap.add_argument('topics', nargs='*', metavar='PATTERN',
                    help='topic patterns (default: /bihap/** /diagnostics /clock)')  # fmt: skip
    ap.add_argument('-o', '--output', default='', help='bag directory to create (default bihap_<date>-<time>)')
    ap.add_argument('--flush-period', type=float, default=0.5,
                    help='max age of data not yet on disk, s (bounds the loss on a crash; default 0.5)')  # fmt: skip
    ap.add_argument('--poll-period', type=float, default=0.5, help='graph poll period for new topics, s')
    ap.add_argument('--fsync', action='store_true', help='fsync at each flush (survive power loss)')
    ap.add_argument('--reindex', metavar='BAG', help='write the summary and metadata.yaml of a crashed bag, then exit')
    args = ap.parse_args(argv)

    if args.reindex:
        try:
            path = reindex(args.reindex)
        except BagError as err:
            print(f'bihap record: {err}', file=sys.stderr)
            return 2
        print(f'reindexed {args.reindex}: {path}')
        return 0
    if not (math.isfinite(args.flush_period) and 0.0 <= args.flush_period <= 5.0):
        ap.error('--flush-period must be in [0, 5] s')
    if not (math.isfinite(args.poll_period) and 0.05 <= args.poll_period <= 10.0):
        ap.error('--poll-period must be in [0.05, 10] s')

    from rclpy.parameter import Parameter  # noqa: PLC0415 - lazy: rclpy-free at import time


    overrides = [
        Parameter('flush_period', Parameter.Type.DOUBLE, float(args.flush_period)),
        Parameter('poll_period', Parameter.Type.DOUBLE, float(args.poll_period)),
        Parameter('fsync', Parameter.Type.BOOL, bool(args.fsync)),
    ]
    if args.output:
        overrides.append(Parameter('output', Parameter.Type.STRING, args.output))
    if args.topics:
        overrides.append(Parameter('topics', Parameter.Type.STRING_ARRAY, list(args.topics)))
    return recorder_node.main(['bihap record', *ros_args], parameter_overrides=overrides)


if __name__ == '__main__':
    sys.exit(main())
