"""``device_emulator`` executable: the emulated Bi-Hap device on a pty or TCP.

Without ROS (no ``--ros-args`` on the command line) it is a plain real-time server::

    device_emulator --transport pty --pty-link /tmp/bihap_device      # prints "PTY /dev/pts/N"
    device_emulator --transport tcp --tcp-port 5760 --key-file ~/.config/bihap/device.key
                                                                      # prints "TCP 127.0.0.1:5760"

With ``--ros-args`` (``ros2 run``/launch) it is a ROS 2 node ``device_emulator`` whose
parameters have the same names (underscores) and which also

* takes the operator's hand from ``/bihap/operator/hand_yaw`` (std_msgs/Float64, rad,
  yaw about world z) or ``/bihap/operator/hand_pose`` (geometry_msgs/PoseStamped,
  full orientation) - whichever arrives last wins;
* in ``clock:=lockstep`` advances the device only with ``/clock`` (device time = sim
  time - first sim time seen);
* publishes ``/diagnostics`` at 1 Hz.

The first stdout line is always the device address ("PTY <path>" or "TCP <host>:<port>").

The pty symlink is replaced at start (a stale one left by a killed emulator included) and
removed at every exit Python can catch: SIGINT, SIGTERM, a crash of the pump, and atexit.
(SIGKILL leaves it; a bridge then never speaks to whatever reuses the pty: it waits for a
device's announce.) Bad parameters or flags: one line on stderr, exit 2. The ROS parameters:
:data:`bihap_device.params.EMULATOR_PARAMETERS` (settings: :class:`~bihap_device.params.EmulatorSettings`).
"""

from __future__ import annotations

import argparse
import atexit
import dataclasses
import signal
import sys
import threading

from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64

from bihap_common.diagnostics import ERROR, OK, WARN, DiagnosticsPublisher
from bihap_common.node_main import run_node
from bihap_common.params import allowed_texts, declare_parameters, exit_bad_parameters
from bihap_common.stamps import stamp_to_seconds

from . import calibration
from .emulator import DeviceEmulator, EmulatorOptions
from .emulator_server import EmulatorServer, PtyTransport, TcpTransport
from .firmware import FirmwareConfig
from .link_model import LinkDelay
from .params import _DESCRIPTIONS, EMULATOR_PARAMETERS, PLANTS, EmulatorSettings, emulator_settings
from .sensors import ImuParams
from .session import load_key

__all__ = ["EmulatorNode", "EmulatorSettings", "build", "main"]


def build(settings: EmulatorSettings) -> tuple[DeviceEmulator, EmulatorServer]:
    """Emulator + transport + server (not started) for ``settings``."""
    settings.validate()
    base = calibration.paper_emulator_options(settings.rendering_mode) if settings.plant == "paper" else \
        EmulatorOptions(config=FirmwareConfig.for_mode(settings.rendering_mode))
    options = dataclasses.replace(base, torque_sensor=settings.torque_sensor,
                                  torque_sensor_params=dataclasses.replace(base.torque_sensor_params,
                                                                           rate=settings.torque_sensor_rate),
                                  imu=dataclasses.replace(ImuParams(), rate=settings.imu_rate,
                                                          fused=settings.imu_fused))
    key = load_key(settings.key_file) if settings.key_file else None  # KeyFileError is a ValueError
    emu = DeviceEmulator(options, seed=settings.seed)
    if settings.transport == "pty":
        transport = PtyTransport(settings.pty_link)
        atexit.register(transport.close)  # the link goes on any exit Python can catch
        if settings.pty_path_file:
            with open(settings.pty_path_file, "w", encoding="utf-8") as f:
                f.write(transport.path + "\n")
    else:
        transport = TcpTransport(settings.tcp_host, settings.tcp_port)
        atexit.register(transport.close)
        if key is None:
            print(f"device_emulator: warning: TCP without key_file: any local process can connect to "
                  f"{transport.describe()} and command this device", file=sys.stderr, flush=True)
    server = EmulatorServer(emu, transport, lockstep=settings.clock == "lockstep", device_id=settings.device_id,
                            key=key, session_timeout=settings.session_timeout,
                            link=LinkDelay(settings.link_delay, settings.link_jitter, seed=settings.seed))
    return emu, server


def _parse_cli(argv: list[str]) -> EmulatorSettings:
    ap = argparse.ArgumentParser(prog="device_emulator", description="Emulated Bi-Hap device.")
    d = EmulatorSettings()
    ap.add_argument("--transport", choices=("pty", "tcp"), default=d.transport)
    ap.add_argument("--tcp-host", default=d.tcp_host)
    ap.add_argument("--tcp-port", type=int, default=d.tcp_port)
    ap.add_argument("--pty-link", default=d.pty_link, help=_DESCRIPTIONS["pty_link"])
    ap.add_argument("--pty-path-file", default=d.pty_path_file, help=_DESCRIPTIONS["pty_path_file"])
    ap.add_argument("--seed", type=int, default=d.seed)
    ap.add_argument("--no-torque-sensor", action="store_true")
    ap.add_argument("--torque-sensor-rate", type=float, default=d.torque_sensor_rate,
                    help=_DESCRIPTIONS["torque_sensor_rate"])
    ap.add_argument("--imu-rate", type=float, default=d.imu_rate, help=_DESCRIPTIONS["imu_rate"])
    ap.add_argument("--no-imu-fused", action="store_true")
    ap.add_argument("--rendering-mode", type=int, choices=(0, 1), default=d.rendering_mode)
    ap.add_argument("--device-id", default=d.device_id, help=_DESCRIPTIONS["device_id"])
    ap.add_argument("--key-file", default=d.key_file, help=_DESCRIPTIONS["key_file"])
    ap.add_argument("--session-timeout", type=float, default=d.session_timeout, help=_DESCRIPTIONS["session_timeout"])
    ap.add_argument("--plant", choices=PLANTS, default=d.plant, help=_DESCRIPTIONS["plant"])
    ap.add_argument("--link-delay", type=float, default=d.link_delay, help=_DESCRIPTIONS["link_delay"])
    ap.add_argument("--link-jitter", type=float, default=d.link_jitter, help=_DESCRIPTIONS["link_jitter"])
    a = ap.parse_args(argv)
    return EmulatorSettings(transport=a.transport, tcp_host=a.tcp_host, tcp_port=a.tcp_port,
                            pty_link=a.pty_link, pty_path_file=a.pty_path_file, clock="realtime",
                            seed=a.seed, torque_sensor=not a.no_torque_sensor,
                            torque_sensor_rate=a.torque_sensor_rate, imu_rate=a.imu_rate,
                            imu_fused=not a.no_imu_fused, rendering_mode=a.rendering_mode,
                            device_id=a.device_id, key_file=a.key_file, session_timeout=a.session_timeout,
                            plant=a.plant, link_delay=a.link_delay, link_jitter=a.link_jitter)


def _run_plain(settings: EmulatorSettings) -> int:
    try:
        emu, server = build(settings)
    except (ValueError, OSError) as exc:
        return exit_bad_parameters("device_emulator", exc)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):  # before the line a supervisor waits for
        signal.signal(sig, lambda *_: stop.set())
    print(server.transport.describe(), flush=True)
    server.start()
    try:
        while not stop.wait(0.2):
            if not server.running():
                print(f"device_emulator: pump stopped: {server.error!r}", file=sys.stderr)
                return 1
    finally:
        server.stop()
        server.transport.close()
    return 0


class EmulatorNode(Node):
    """ROS shell of the emulator: parameters, operator input, /clock, diagnostics."""

    def __init__(self) -> None:
        super().__init__("device_emulator")
        values = declare_parameters(self, EMULATOR_PARAMETERS)
        self.add_on_set_parameters_callback(
            lambda params: SetParametersResult(successful=False, reason="read-only after start")
            if any(x.name in _DESCRIPTIONS for x in params) else SetParametersResult(successful=True))
        self.settings = emulator_settings(values)  # ValueError -> run_node: one line, exit 2
        self.emu, self.server = build(self.settings)
        self._clock0: float | None = None
        self._refused_prev = (0, 0)
        self.create_subscription(Float64, "/bihap/operator/hand_yaw", self._on_yaw, 10)
        self.create_subscription(PoseStamped, "/bihap/operator/hand_pose", self._on_pose, 10)
        if self.settings.clock == "lockstep":
            self.create_subscription(Clock, "/clock", self._on_clock, qos_profile_sensor_data)
        self.diagnostics = DiagnosticsPublisher(self)
        self.create_timer(1.0, self._diagnostics)
        self.server.start()

    def _on_yaw(self, msg: Float64) -> None:
        self.server.call(lambda emu, yaw: emu.set_hand_orientation(yaw), float(msg.data))

    def _on_pose(self, msg: PoseStamped) -> None:
        o = msg.pose.orientation
        if not self.server.call(lambda emu, q: emu.set_hand_quaternion(q), (o.x, o.y, o.z, o.w)):
            self.get_logger().warning("hand pose rejected: quaternion without a finite, non-zero norm",
                                      throttle_duration_sec=1.0)

    def _on_clock(self, msg: Clock) -> None:
        t = stamp_to_seconds(msg.clock)
        if self._clock0 is None:
            self._clock0 = t
        self.server.set_time(t - self._clock0)

    def _diagnostics(self) -> None:
        emu, ts = self.emu, self.server.transport.stats
        link = self.server.sessions
        ok = self.server.running()
        refused = (link.stats.auth_failures, link.stats.rx_unauthenticated)
        new = (refused[0] - self._refused_prev[0], refused[1] - self._refused_prev[1])
        self._refused_prev = refused
        session = link.session
        who = ("no host" if session is None else
               f"host peer {link.active} ({'authenticated' if session.authenticated else 'unauthenticated'})")
        level = OK if ok else ERROR
        message = f"running; session: {who}" if ok else f"pump stopped: {self.server.error!r}"
        if ok and any(new):
            level = WARN
            message += f"; refused {new[0]} handshakes and {new[1]} unauthenticated frames in the last second"
        values = {
            "device_time_s": f"{emu.time:.3f}", "ticks": emu.stats.ticks,
            "frames_out": emu.stats.frames_out, "watchdog_trips": emu.firmware.watchdog_trips,
            "rx_rejected": emu.firmware.rx_rejected, "config_rejected": emu.firmware.config_rejected,
            "bytes_dropped": ts.bytes_dropped, "rendering_mode": emu.firmware.config.mode,
            "clock": self.settings.clock, "device_id": link.device_id,
            "authentication": "HMAC-SHA256" if link.key is not None else "none",
            "sessions": link.stats.sessions, "takeovers": link.stats.takeovers,
            "auth_failures": link.stats.auth_failures, "rx_unauthenticated": link.stats.rx_unauthenticated,
            "bad_mac": link.stats.bad_mac, "replays": link.stats.replays, "rx_corrupt": link.stats.rx_corrupt,
            "clients": ts.clients, "clients_refused": ts.refused, "hand_rejected": emu.stats.hand_rejected,
            "plant": self.settings.plant, "link_delay_s": self.settings.link_delay,
            "link_jitter_s": self.settings.link_jitter,
        }
        self.diagnostics.publish_status("bihap_device: device_emulator", level, message, values,
                                        hardware_id=self.server.transport.describe())

    def close(self) -> None:
        """Stop the pump and close the link (the pty symlink goes)."""
        if hasattr(self, "server"):
            self.server.stop()
            self.server.transport.close()

    def destroy_node(self) -> None:
        """Stop the emulator first, then the ROS entities."""
        self.close()
        super().destroy_node()


def _make_ros_node() -> EmulatorNode:
    node = EmulatorNode()
    print(node.server.transport.describe(), flush=True)  # the first stdout line: the device address
    return node


def _run_ros(args: list[str]) -> int:
    return run_node(_make_ros_node, "device_emulator", args, allowed=allowed_texts(EMULATOR_PARAMETERS),
                    bad_parameter_errors=(OSError,))


def main(args: list[str] | None = None) -> int:
    """Entry point of ``device_emulator`` (see the module docstring)."""
    argv = sys.argv[1:] if args is None else list(args)
    if "--ros-args" in argv:
        return _run_ros(sys.argv if args is None else ["device_emulator", *argv])
    return _run_plain(_parse_cli(argv))


if __name__ == "__main__":
    sys.exit(main())
