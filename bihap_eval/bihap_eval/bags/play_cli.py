"""``./bihap play BAG``: replay a bag with its original timing (runs the ``player`` node in-process).

    ./bihap play BAG [--rate R] [--start S] [--topics PATTERN ...] [--loop]
                     [--clock {none,bag,playback}] [--clock-rate HZ] [--wait-for-subscribers N]

Messages are published as the recorded bytes (nothing is re-encoded). A recorded
``/clock`` is replayed only with ``--clock bag``; ``--clock playback`` publishes
``/clock`` from the playback position instead.
"""

from __future__ import annotations

import argparse
import sys

from bihap_eval.bags import player as player_node
from bihap_eval.bags.ros_io import split_ros_args

__all__ = ['main']


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``./bihap play``; returns the exit code."""
    argv, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog='bihap play',
                                 description='replay a bag with its original timing, as the recorded bytes')
    ap.add_argument('bag', help='bag directory (complete or crash-truncated)')
    ap.add_argument('--rate', type=float, default=1.0, help='speed factor (default 1)')
    ap.add_argument('--start', type=float, default=0.0, help='skip this much of the bag start, s')
    ap.add_argument('--topics', nargs='+', default=['**'], metavar='PATTERN', help='topic patterns to play')
    ap.add_argument('--loop', action='store_true', help='restart at the end')
    ap.add_argument('--clock', choices=('none', 'bag', 'playback'), default='none', help='/clock handling')
    ap.add_argument('--clock-rate', type=float, default=100.0, help="/clock rate with --clock playback, Hz")
    ap.add_argument('--wait-for-subscribers', type=int, default=0, metavar='N',
                    help='start when every topic has N subscribers (at most --wait-timeout s)')  # fmt: skip
    ap.add_argument('--wait-timeout', type=float, default=10.0, help='s')
    args = ap.parse_args(argv)
    if not 0.01 <= args.rate <= 100.0:
        ap.error('--rate must be in [0.01, 100]')
    if not 0.0 <= args.start:
        ap.error('--start must be >= 0')

    from rclpy.parameter import Parameter  # noqa: PLC0415 - lazy: rclpy-free at import time


    overrides = [
        Parameter('bag', Parameter.Type.STRING, args.bag),
        Parameter('rate', Parameter.Type.DOUBLE, float(args.rate)),
        Parameter('start_offset', Parameter.Type.DOUBLE, float(args.start)),
        Parameter('loop', Parameter.Type.BOOL, bool(args.loop)),
        Parameter('topics', Parameter.Type.STRING_ARRAY, list(args.topics)),
        Parameter('clock', Parameter.Type.STRING, args.clock),
        Parameter('clock_rate', Parameter.Type.DOUBLE, float(args.clock_rate)),
        Parameter('wait_for_subscribers', Parameter.Type.INTEGER, int(args.wait_for_subscribers)),
        Parameter('wait_timeout', Parameter.Type.DOUBLE, float(args.wait_timeout)),
    ]
    return player_node.main(['bihap play', *ros_args], parameter_overrides=overrides)


if __name__ == '__main__':
    sys.exit(main())
