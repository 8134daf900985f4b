"""Stock parts over real ptys: the emulated GY-95T stream read by the host's decoder into the
orientation estimate, its rate command echoed and applied."""

import threading
import time

import numpy as np
import pytest

from bihap_device import gy95t as g
from bihap_device.link import SerialLink, wait_for
from bihap_device.orientation import OrientationEstimator
from bihap_device.stock_emulator import StockEmulator


@pytest.fixture
def stock(tmp_path):
    emu = StockEmulator(str(tmp_path / "imu"), str(tmp_path / "foc"), seed=3,
                        operator=lambda t: (0.5 * t, 0.0, 0.0))
    emu.start()
    yield emu, tmp_path
    emu.close()


class _ImuHost:
    def __init__(self, url):
        self.lock = threading.Lock()
        self.stream = g.Gy95tImuStream(rate=200.0)
        self.est = OrientationEstimator()
        self.samples, self.yaws, self.arrivals = [], [], []
        self.link = SerialLink(url, on_bytes=self._on_bytes, baudrate=115200)

    def _on_bytes(self, data):
        with self.lock:
            for s in self.stream.feed(data):
                self.samples.append(s)
                self.arrivals.append(time.monotonic())
                self.yaws.append(self.est.update(s).yaw)


def test_gy95t_stream_over_a_pty_gives_the_orientation(stock):
    emu, tmp = stock
    host = _ImuHost(str(tmp / "imu"))
    host.link.start()
    try:
        assert wait_for(lambda: len(host.samples) >= 300, 10.0)
        with host.lock:
            n0, t0 = len(host.samples), host.arrivals[-1]
        time.sleep(1.0)
        with host.lock:
            n1, t1 = len(host.samples), host.arrivals[-1]
            stats = host.stream.decoder.stats
            stamps = np.array([x.stamp_us for x in host.samples[n0:n1]]) * 1e-6
            yaws = np.unwrap(np.array(host.yaws[n0:n1]))
        rate = (n1 - n0) / (t1 - t0)
        print(f"GY-95T over pty: {rate:.0f} frames/s (arrivals), {stats}")
        assert 60.0 < rate < 400.0  # 200 Hz nominal; arrivals on a busy machine come in bursts
        # the orientation follows the emulated hand (yaw 0.5 rad/s of the module's time, i.e. of the
        # sample stamps n / rate): after removing the constant offset, within 0.5 deg everywhere
        err = yaws - 0.5 * stamps
        print(f"orientation error spread {np.degrees(np.ptp(err)):.3f} deg over {len(err)} samples")
        assert np.degrees(np.ptp(err)) < 0.5
        assert stats.bad_checksum == 0 and stats.inconsistent == 0
        # the rate command is echoed and applied
        assert host.link.write(g.rate_command(50))
        assert wait_for(lambda: host.stream.decoder.stats.echoes >= 1, 5.0)
        assert host.stream.decoder.echoes[-1] == g.rate_command(50)
        time.sleep(0.3)
        with host.lock:
            n2, t2 = len(host.samples), time.monotonic()
        time.sleep(1.0)
        with host.lock:
            rate50 = (len(host.samples) - n2) / (time.monotonic() - t2)
        assert rate50 < 0.5 * rate and rate50 > 15.0  # 50 Hz now, not 200 (arrivals: loose bounds)
    finally:
        host.link.stop()


def _board(emu, fn):
    return emu.call(fn, emu.board)


@pytest.mark.parametrize("echo", [False, True])
def test_simplefoc_driver_over_a_pty(tmp_path, echo):
    from bihap_device.commander import MON_VEL, MON_VOLT_Q, BoardOptions
    from bihap_device.simplefoc_link import SimpleFocConfig, SimpleFocDriver

    emu = StockEmulator(str(tmp_path / "imu"), str(tmp_path / "foc"), seed=1, board=BoardOptions(echo=echo))
    emu.start()
    replies = []
    drv = SimpleFocDriver(SimpleFocConfig(url=str(tmp_path / "foc"), vel_i=15.0, monitor_downsample=20),
                          on_reply=replies.append)
    drv.start()
    try:
        # the setup lines reach the board: velocity mode, the gains, monitoring of Vq and velocity
        assert wait_for(lambda: drv.stats.monitor >= 5, 10.0)
        assert _board(emu, lambda b: (b.controller, b.torque_controller, b.enabled, b.pid.I, b.monitor_variables,
                                      b.monitor_downsample)) == ("vel", "volt", True, 15.0, MON_VOLT_Q | MON_VEL, 20)
        kinds = {r.kind for r in replies}
        assert {"motion", "torque_type", "pid_vel", "limit", "monitor_set", "monitor_downsample", "status",
                "target", "monitor"} <= kinds
        assert ("echo" in kinds) == echo
        assert drv.parser.stats.unparsed == 0 and drv.parser.stats.errors == 0
        # +5 mN*m on the body: the wheel target runs negative at -tau/J = -104 rad/s^2, the board follows
        for _ in range(25):
            drv.set_torque(0.005)
            time.sleep(0.02)
        assert wait_for(lambda: drv.state.speed < -20.0, 5.0), drv.snapshot()
        board_target = _board(emu, lambda b: b.target)
        assert board_target < -20.0 and abs(board_target - drv.state.speed_target) < 15.0
        assert abs(drv.state.voltage_q) <= 6.0
        # a line the parser cannot place is logged and counted
        emu.call(lambda: emu.foc_pty.write(b"garbage from the board\r\n"))
        assert wait_for(lambda: drv.parser.stats.unparsed == 1, 5.0)
        assert drv.parser.last_unparsed == "garbage from the board"
        # the ROS side goes quiet: the host watchdog ramps the target to zero and sends M0 within
        # the watchdog time of the last fresh torque (driver clock; the exact bound is the unit
        # test's, here 0.25 s of slack for a command loop that a busy machine wakes late)
        # (the ramp can bring the board's target to 0 a moment before the driver sends M0: wait for both)
        assert wait_for(lambda: drv.state.stale and _board(emu, lambda b: b.target) == 0.0
                        and drv.stats.zero_sent_at is not None, 5.0)
        assert drv.stats.stale == 1
        assert drv.stats.zero_sent_at - drv.stats.stale_since <= drv.config.watchdog_time + 0.25
    finally:
        drv.stop()
        # a clean stop disables the motor (the wheel coasts)
        assert wait_for(lambda: not _board(emu, lambda b: b.enabled), 5.0)
        emu.close()
