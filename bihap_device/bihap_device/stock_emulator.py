"""Emulated stock parts (rclpy-free): a GY-95T and a SimpleFOC board, each on its own pty.

The "stock parts" configuration of the device has no Bi-Hap firmware: the host reads the
GY-95T's own UART frames (:mod:`bihap_device.gy95t`) and drives a stock SimpleFOC board
through its ASCII Commander (:mod:`bihap_device.commander`). This emulator presents both::

    python -m bihap_device.stock_emulator --gy95t-link /tmp/bihap_imu --simplefoc-link /tmp/bihap_foc
    # prints "GY95T PTY /dev/pts/N" and "SIMPLEFOC PTY /dev/pts/M", one line each, then serves

* GY-95T: frames at the module's rate (200 Hz; ``A4 06 02 <code>`` changes it, and every
  valid command is echoed) from the device's simulated orientation: the IMU model of
  :mod:`bihap_device.sensors` (gyro bias and noise, on-board fused quaternion) driven by the
  operator's hand (``--yaw-rate`` rad/s, or :meth:`StockEmulator.set_hand_orientation`).
* SimpleFOC: :class:`~bihap_device.commander.SimpleFocBoard` (velocity mode, Commander
  replies and monitoring like the library, flywheel physics) at 1 kHz.

Real time; SIGINT / SIGTERM close both ptys and remove the links. Bad arguments: exit 2.
"""

from __future__ import annotations

import argparse
import atexit
import math
import random
import signal
import sys
import threading
import time
from typing import Callable

from . import gy95t
from . import quaternion as qt
from .commander import BoardOptions, SimpleFocBoard
from .emulator_server import PtyTransport
from .sensors import ImuModel, ImuParams


class Gy95tEmulator:
    """The GY-95T module: IMU model + the module's command handling, frames on demand.

    operator: ``f(t) -> (yaw, pitch, roll)`` rad, evaluated at every sample (else the
    orientation set last). temperature: degC in the frames.
    """

    def __init__(self, *, seed: int = 0, rate: float = 200.0, operator: Callable[[float], tuple] | None = None,
                 temperature: float = 25.0) -> None:
        self.module = gy95t.Gy95tModule(rate=rate)
        self.imu = ImuModel(ImuParams(rate=rate, fused=True), random.Random(seed))
        self.operator = operator
        self.temperature = temperature
        self.hand = qt.IDENTITY
        self.time = 0.0
        self.frames = 0
        self._next = 0.0

    def set_hand_orientation(self, yaw: float, pitch: float = 0.0, roll: float = 0.0) -> None:
        self.hand = qt.from_euler(yaw, pitch, roll)

    def receive(self, data: bytes) -> bytes:
        """Host bytes in (commands); the echoes out."""
        return self.module.receive(data)

    def advance_to(self, t: float) -> bytes:
        """The frames of every sample time up to ``t`` s."""
        out = bytearray()
        while self._next <= t:
            period = 1.0 / self.module.rate
            if self.operator is not None:
                ypr = self.operator(self._next)
                if ypr is not None and all(math.isfinite(v) for v in ypr):
                    self.hand = qt.from_euler(*ypr)
            fields = self.imu.sample(self.hand, period)
            out += gy95t.encode_frame(gy95t.frame_from_imu(fields, self.temperature), self.module.ranges)
            self.frames += 1
            self._next += period
        self.time = t
        return bytes(out)


class StockEmulator:
    """Both parts behind ptys, pumped in real time by a thread (:meth:`start` / :meth:`stop`)."""

    def __init__(self, gy95t_link: str = "", simplefoc_link: str = "", *, seed: int = 0,
                 operator: Callable[[float], tuple] | None = None, board: BoardOptions | None = None,
                 imu_rate: float = 200.0) -> None:
        self.imu = Gy95tEmulator(seed=seed, rate=imu_rate, operator=operator)
        self.board = SimpleFocBoard(board)
        self.imu_pty = PtyTransport(gy95t_link)
        try:
            self.foc_pty = PtyTransport(simplefoc_link)
        except Exception:
            self.imu_pty.close()
            raise
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    def call(self, fn, *args):
        """Run ``fn(*args)`` under the pump's lock (e.g. to read the board's state)."""
        with self._lock:
            return fn(*args)

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="bihap-stock-emulator", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)

    def close(self) -> None:
        self.stop()
        self.imu_pty.close()
        self.foc_pty.close()

    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def _run(self) -> None:
        t0 = time.monotonic()
        try:
            while not self._stop.is_set():
                now = time.monotonic() - t0
                with self._lock:
                    data = self.imu_pty.read()
                    if data:
                        echo = self.imu.receive(data)
                        if echo:
                            self.imu_pty.write(echo)
                    frames = self.imu.advance_to(now)
                    if frames:
                        self.imu_pty.write(frames)
                    data = self.foc_pty.read()
                    if data:
                        self.board.receive(data)
                    self.board.advance_to(now)
                    out = self.board.read()
                    if out:
                        self.foc_pty.write(out)
                time.sleep(0.001)
        except BaseException as exc:  # reported by main
            self.error = exc


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="stock_emulator", description="Emulated GY-95T and SimpleFOC board on ptys.")
    ap.add_argument("--gy95t-link", default="/tmp/bihap_imu", help="symlink made to the GY-95T pty")
    ap.add_argument("--simplefoc-link", default="/tmp/bihap_foc", help="symlink made to the SimpleFOC pty")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--yaw-rate", type=float, default=0.0, help="the hand turns at this rate about z, rad/s")
    ap.add_argument("--echo", action="store_true", help="the board's Commander echoes (third constructor argument)")
    ap.add_argument("--board-watchdog", type=float, default=None,
                    help="s without a command before the sketch zeroes the target (default: none, like a stock sketch)")
    try:
        a = ap.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    if a.board_watchdog is not None and not (math.isfinite(a.board_watchdog) and a.board_watchdog > 0):
        print(f"stock_emulator: --board-watchdog {a.board_watchdog}: must be > 0", file=sys.stderr)
        return 2
    rate = a.yaw_rate
    try:
        emu = StockEmulator(a.gy95t_link, a.simplefoc_link, seed=a.seed,
                            operator=(lambda t: (rate * t, 0.0, 0.0)) if rate else None,
                            board=BoardOptions(echo=a.echo, watchdog=a.board_watchdog))
    except OSError as exc:
        print(f"stock_emulator: {exc}", file=sys.stderr)
        return 2
    atexit.register(emu.close)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):  # before the lines a supervisor waits for
        signal.signal(sig, lambda *_: stop.set())
    print(f"GY95T {emu.imu_pty.describe()}", flush=True)
    print(f"SIMPLEFOC {emu.foc_pty.describe()}", flush=True)
    emu.start()
    try:
        while not stop.wait(0.2):
            if not emu.running():
                print(f"stock_emulator: pump stopped: {emu.error!r}", file=sys.stderr)
                return 1
    finally:
        emu.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
