#!/usr/bin/env python3
"""Benchmark of the wire protocol: encode and stream-decode throughput (prints numbers).

    python bihap_device/scripts/bench_protocol.py [--frames N]

Also prints the device's link load at its nominal rates (IMU 200 Hz, torque sensor
500 Hz, motor state 100 Hz, status 10 Hz) and the emulator's speed versus real time.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from bihap_device import protocol as p  # noqa: E402
from bihap_device.emulator import DeviceEmulator  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200_000)
    args = ap.parse_args()
    samples = {
        "ImuSample": p.ImuSample(gyro_z=0.1, accel_z=9.81, quat_w=1.0, flags=1),
        "TorqueSensorSample": p.TorqueSensorSample(torque_z=0.01),
        "MotorState": p.MotorState(speed=50.0),
        "TorqueCommand": p.TorqueCommand(torque=0.01),
    }
    for name, msg in samples.items():
        n = args.frames
        t0 = time.perf_counter()
        for _ in range(n):
            frame = p.encode(msg)
        t_enc = time.perf_counter() - t0
        stream = frame * n
        dec = p.StreamDecoder()
        t0 = time.perf_counter()
        chunk = 4096
        count = 0
        for i in range(0, len(stream), chunk):
            count += len(dec.feed(stream[i:i + chunk]))
        t_dec = time.perf_counter() - t0
        assert count == n and dec.stats.dropped == 0
        print(f"{name:20s} {len(frame):3d} B/frame  encode {n / t_enc / 1e3:8.1f} kframe/s "
              f"({t_enc / n * 1e6:5.2f} us)  decode {n / t_dec / 1e3:8.1f} kframe/s "
              f"({t_dec / n * 1e6:5.2f} us, {len(stream) / t_dec / 1e6:5.1f} MB/s)")
    rates = {"ImuSample": 200, "TorqueSensorSample": 500, "MotorState": 100}
    load = sum(len(p.encode(samples[k])) * r for k, r in rates.items()) + 10 * len(p.encode(p.Status()))
    print(f"device -> host load at nominal rates: {load / 1e3:.1f} kB/s "
          f"({load * 10 / 921600 * 100:.0f} % of a 921600 baud UART, 8N1)")
    emu = DeviceEmulator(seed=0)
    t0 = time.perf_counter()
    emu.advance_to(10.0)
    emu.read()
    wall = time.perf_counter() - t0
    print(f"emulator: 10 s of device time in {wall:.2f} s ({10.0 / wall:.1f}x real time)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
