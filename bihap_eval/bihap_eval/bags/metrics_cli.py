"""``./bihap metrics BAG [--json]``: the paper's metrics, offline from a recorded bag.

Finds the tracking pairs a bag holds (:mod:`bihap_eval.bags.signals`: goal vs object
yaw, commanded vs measured torque) and computes every metric each supports:

- always: RMSE (Eq. 7), sample count, duration;
- a continuously varying desired signal (a sine): latency at its dominant
  frequency (Eq. 8; each signal's phase from its own samples), that frequency and
  the amplitude ratio (gain);
- a piecewise-constant desired signal (square wave, steps): overshoot (Eq. 9,
  p_d = the commanded amplitude), per-step overshoot, 0 -> 90 % rise time, the
  number of steps; with three or more steps (a square wave) also the latency
  (of the held desired signal: the steps as the device/policy receives them);
- yaw pairs: fit count (Eq. 10, |e| <= 1.6 deg) and targets completed (held 1.6 s).

Units: rad or N·m for RMSE, s for latency and rise time, % for overshoots, Hz for
frequencies. Times come from the header stamps unless ``--time-base receive``
(a pair without set stamps falls back to receive times; the output says which).
No rclpy: this runs anywhere the bag can be read.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from bihap_eval import metrics as mt
from bihap_eval.bags.signals import TrackingPair, extract_signals, tracking_pairs
from bihap_eval.bags.storage import BagError, BagReader

__all__ = ['bag_metrics', 'analyse_pair', 'main']


def _f(x: float) -> float | None:
    """JSON-safe float (None for NaN/Inf)."""
    x = float(x)
    return x if math.isfinite(x) else None


def analyse_pair(
    pair: TrackingPair,
    *,
    tolerance: float = mt.FIT_TOLERANCE_RAD,
    hold_time: float = mt.HOLD_TIME_S,
) -> dict[str, Any]:
    """Every metric a pair supports, as a JSON-ready dict (see the module docstring)."""
    t, d, m = pair.t, pair.desired, pair.measured
    res: dict[str, Any] = {
        'desired_topic': pair.desired_topic,
        'measured_topic': pair.measured_topic,
        'unit': pair.unit,
        'time_base': pair.time_base,
        'samples': int(t.size),
        'duration_s': _f(t[-1] - t[0]),
        'rmse': _f(mt.rmse(m, d)),
    }
    span = float(np.ptp(d))
    changes = np.abs(np.diff(d)) > 1e-9 * max(span, 1e-300)
    steps = mt.detect_steps(d) if span > 0 else []
    if span == 0.0:
        kind = 'constant'
    elif steps and np.count_nonzero(changes) <= 3 * len(steps):
        kind = 'step'
    else:
        kind = 'continuous'
    res['kind'] = kind
    if kind == 'continuous' or (kind == 'step' and len(steps) >= 3):
        try:
            if kind == 'continuous' and pair.t_desired_own.size >= 8:
                # phases from each signal's own samples: no zero-order-hold delay
                lag = mt.phase_lag(t, m, pair.desired_own, t_desired=pair.t_desired_own)
            else:
                lag = mt.phase_lag(t, m, d)
            res.update(latency_s=_f(lag.latency), frequency_hz=_f(lag.frequency), gain=_f(lag.gain))
        except ValueError as err:
            res['latency_error'] = str(err)
    if kind == 'step':
        if len(steps) >= 2:
            reference = 0.5 * (float(np.max(d)) + float(np.min(d)))
            amplitude = 0.5 * span
        else:
            reference = steps[0].before
            amplitude = abs(steps[0].size)
        rts = mt.rise_times(t, m, d)
        reached = rts[np.isfinite(rts)]
        res.update(
            amplitude=_f(amplitude),
            reference=_f(reference),
            overshoot_pct=_f(mt.overshoot(m, amplitude, reference=reference)),
            step_overshoot_pct=_f(mt.step_overshoot(m, d)),
            rise_time_s=_f(float(np.mean(reached))) if reached.size else None,
            steps=len(steps),
            steps_reached=int(reached.size),
        )
    if pair.angular:
        e = pair.error
        res.update(
            fit_count=mt.fit_count(e, tolerance),
            fit_fraction=_f(mt.fit_count(e, tolerance) / e.size),
            fit_tolerance_rad=tolerance,
            completions=mt.count_completions(t, e, tolerance, hold_time),
            hold_time_s=hold_time,
        )
    return res


def bag_metrics(
    path: Path | str,
    *,
    time_base: str = 'header',
    tolerance: float = mt.FIT_TOLERANCE_RAD,
    hold_time: float = mt.HOLD_TIME_S,
) -> dict[str, Any]:
    """Extract the bag's signals and compute every metric they support."""
    reader = BagReader(path)
    t0 = time.perf_counter()
    sig = extract_signals(path)
    t_extract = time.perf_counter() - t0
    pairs = tracking_pairs(sig, time_base=time_base)
    out: dict[str, Any] = {
        'bag': str(path),
        'complete': reader.indexed,
        'truncated': sig.truncated,
        'signals': {k: {'topic': s.topic, 'samples': len(s), 'unit': s.unit} for k, s in sig.series.items()},
        'dropped': sig.dropped,
        'decode': {
            'messages': sig.messages_decoded,
            'seconds': round(t_extract, 6),
            'messages_per_s': _f(sig.messages_decoded / t_extract) if t_extract > 0 else None,
        },
        'pairs': {name: analyse_pair(p, tolerance=tolerance, hold_time=hold_time) for name, p in pairs.items()},
    }
    if not pairs:
        out['note'] = (
            'no tracking pair in this bag: needs /bihap/object/pose with /bihap/task/goal or '
            '/bihap/end_effect_target, or /bihap/feedback/command with /bihap/device/torque_sensor'
        )
    return out


def _print_human(res: dict[str, Any], file: Any) -> None:
    print(f"bag: {res['bag']}  ({'complete' if res['complete'] else 'no index/metadata: scanned'}"
          f"{', truncated' if res['truncated'] else ''})", file=file)  # fmt: skip
    dec = res['decode']
    print(f"decoded {dec['messages']} messages in {dec['seconds']:.3f} s", file=file)
    for k, n in res['dropped'].items():
        print(f'  dropped {n}: {k}', file=file)
    if res.get('note'):
        print(res['note'], file=file)
    for name, p in res['pairs'].items():
        print(f"\n[{name}] {p['desired_topic']} (desired) vs {p['measured_topic']} (measured)", file=file)
        for key, value in p.items():
            if key in ('desired_topic', 'measured_topic'):
                continue
            if isinstance(value, float):
                value = f'{value:.6g}'
            print(f'  {key:<20} {value}', file=file)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``./bihap metrics``."""
    ap = argparse.ArgumentParser(
        prog='bihap metrics',
        description="the paper's metrics (RMSE, latency, overshoot, rise time, fit count), offline from a recorded bag")
    ap.add_argument('bag', type=Path, help='bag directory (or .mcap file); crash-truncated bags work too')
    ap.add_argument('--json', action='store_true', help='print JSON instead of a table')
    ap.add_argument('--time-base', choices=('header', 'receive'), default='header',
                    help='sample times: message header stamps (default) or bag receive times')  # fmt: skip
    ap.add_argument('--tolerance-deg', type=float, default=math.degrees(mt.FIT_TOLERANCE_RAD),
                    help='fit-count tolerance in degrees (default 1.6)')  # fmt: skip
    ap.add_argument('--hold', type=float, default=mt.HOLD_TIME_S, help='completion hold time in s (default 1.6)')
    args = ap.parse_args(argv)
    if not (args.tolerance_deg >= 0 and math.isfinite(args.tolerance_deg)):
        ap.error('--tolerance-deg must be finite and >= 0')
    if not (args.hold >= 0 and math.isfinite(args.hold)):
        ap.error('--hold must be finite and >= 0')
    try:
        res = bag_metrics(
            args.bag, time_base=args.time_base, tolerance=math.radians(args.tolerance_deg), hold_time=args.hold
        )
    except BagError as err:
        print(f'bihap metrics: {err}', file=sys.stderr)
        return 2
    if args.json:
        json.dump(res, sys.stdout, indent=2, ensure_ascii=False)
        sys.stdout.write('\n')
    else:
        _print_human(res, sys.stdout)
    return 0


if __name__ == '__main__':
    sys.exit(main())
