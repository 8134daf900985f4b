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
device's announce.) Bad parameters or flags: one line on stderr, exit 2.
"""

from __future__ import annotations

import argparse
import atexit
import dataclasses
import ipaddress
import math
import signal
import sys
import threading
from dataclasses import dataclass

from . import protocol as p
from .emulator import DeviceEmulator, EmulatorOptions
from .emulator_server import EmulatorServer, PtyTransport, TcpTransport
from .firmware import FirmwareConfig
from .params import exit_bad_parameters
from .sensors import ImuParams
from .session import load_key


@dataclass
class EmulatorSettings:
    """Settings shared by the CLI flags and the ROS parameters (same names).

    transport: 'pty' | 'tcp'. tcp_host / tcp_port: TCP listen address (port 0 = any free).
    pty_link: symlink made to point at the pty ('' = none). pty_path_file: file the pty
    path is written to ('' = none). clock: 'realtime' | 'lockstep' (lockstep needs ROS).
    seed: noise seed. torque_sensor: emit rig torque-sensor samples (500 Hz).
    imu_fused: send the IMU's fused quaternion. rendering_mode: firmware mode at boot
    (0 velocity PID, 1 feed-forward; a host Config changes it). device_id: the id the
    device answers the handshake with. key_file: the shared key ('' = an unauthenticated
    device: any host that can open the pty / reach the port may command it; refused for a
    TCP address other than loopback). session_timeout: host silence that ends its session, s.
    """

    transport: str = "pty"
    tcp_host: str = "127.0.0.1"
    tcp_port: int = 5760
    pty_link: str = ""
    pty_path_file: str = ""
    clock: str = "realtime"
    seed: int = 0
    torque_sensor: bool = True
    imu_fused: bool = True
    rendering_mode: int = 0
    device_id: str = "bihap-emulator"
    key_file: str = ""
    session_timeout: float = 1.0

    def validate(self) -> None:
        """Raise ValueError on an invalid setting (the message names it, its value, what is allowed)."""
        if self.transport not in ("pty", "tcp"):
            raise ValueError(f"transport = {self.transport!r}: allowed 'pty' or 'tcp'")
        if self.clock not in ("realtime", "lockstep"):
            raise ValueError(f"clock = {self.clock!r}: allowed 'realtime' or 'lockstep'")
        if not 0 <= self.tcp_port <= 65535:
            raise ValueError(f"tcp_port = {self.tcp_port}: outside the allowed range [0, 65535]")
        if self.rendering_mode not in (p.MODE_VELOCITY_PID, p.MODE_FEEDFORWARD):
            raise ValueError(f"rendering_mode = {self.rendering_mode}: allowed 0 or 1")
        if not (math.isfinite(self.session_timeout) and 0.1 <= self.session_timeout <= 60.0):
            raise ValueError(f"session_timeout = {self.session_timeout}: outside the allowed range [0.1, 60] s")
        try:
            p.encode_device_id(self.device_id)
        except p.ProtocolError as exc:
            raise ValueError(f"device_id = {self.device_id!r}: {exc}") from None
        if self.transport == "tcp" and not self.key_file and not _loopback(self.tcp_host):
            raise ValueError(f"tcp_host = {self.tcp_host!r}: an unauthenticated device listens on loopback only; "
                             "set key_file to listen on a network")


def _loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


_DESCRIPTIONS = {
    "transport": "device link: 'pty' or 'tcp'",
    "tcp_host": "TCP listen address",
    "tcp_port": "TCP listen port (0 = any free port)",
    "pty_link": "symlink to the pty slave, '' for none (a bridge can use this fixed path)",
    "pty_path_file": "file to write the pty slave path to, '' for none",
    "clock": "'realtime' (wall clock) or 'lockstep' (advance with /clock)",
    "seed": "noise seed of the IMU and torque sensor",
    "torque_sensor": "emit the test rig's torque-sensor samples (500 Hz)",
    "imu_fused": "send the IMU's on-board fused quaternion (else raw gyro/accel only)",
    "rendering_mode": "firmware rendering mode at boot: 0 velocity PID (paper), 1 feed-forward",
    "device_id": "the id this device answers the handshake with (printable ASCII, <= 16 bytes)",
    "key_file": "shared key file (hex or raw, chmod 600); '' = an unauthenticated device (loopback TCP or pty)",
    "session_timeout": "host silence that ends its session (s)",
}


def build(settings: EmulatorSettings) -> tuple[DeviceEmulator, EmulatorServer]:
    """Emulator + transport + server (not started) for ``settings``."""
    settings.validate()
    options = EmulatorOptions(
        torque_sensor=settings.torque_sensor,
        imu=dataclasses.replace(ImuParams(), fused=settings.imu_fused),
        config=FirmwareConfig.for_mode(settings.rendering_mode),
    )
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
                            key=key, session_timeout=settings.session_timeout)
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
    ap.add_argument("--no-imu-fused", action="store_true")
    ap.add_argument("--rendering-mode", type=int, choices=(0, 1), default=d.rendering_mode)
    ap.add_argument("--device-id", default=d.device_id, help=_DESCRIPTIONS["device_id"])
    ap.add_argument("--key-file", default=d.key_file, help=_DESCRIPTIONS["key_file"])
    ap.add_argument("--session-timeout", type=float, default=d.session_timeout, help=_DESCRIPTIONS["session_timeout"])
    a = ap.parse_args(argv)
    return EmulatorSettings(transport=a.transport, tcp_host=a.tcp_host, tcp_port=a.tcp_port,
                            pty_link=a.pty_link, pty_path_file=a.pty_path_file, clock="realtime",
                            seed=a.seed, torque_sensor=not a.no_torque_sensor,
                            imu_fused=not a.no_imu_fused, rendering_mode=a.rendering_mode,
                            device_id=a.device_id, key_file=a.key_file, session_timeout=a.session_timeout)


def _run_plain(settings: EmulatorSettings) -> int:
    try:
        emu, server = build(settings)
    except (ValueError, OSError) as exc:
        return exit_bad_parameters("device_emulator", exc)
    print(server.transport.describe(), flush=True)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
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


def _run_ros(args: list[str]) -> int:
    import rclpy
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    from rclpy.qos import qos_profile_sensor_data
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import PoseStamped
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64

    class EmulatorNode(Node):
        """ROS shell of the emulator: parameters, operator input, /clock, diagnostics."""

        def __init__(self) -> None:
            super().__init__("device_emulator")
            d = EmulatorSettings()
            for name in _DESCRIPTIONS:
                default = getattr(d, name)
                desc = ParameterDescriptor(description=_DESCRIPTIONS[name], read_only=True)
                if name == "tcp_port":
                    desc.integer_range = [IntegerRange(from_value=0, to_value=65535, step=1)]
                if name == "rendering_mode":
                    desc.integer_range = [IntegerRange(from_value=0, to_value=1, step=1)]
                if name == "session_timeout":
                    desc.floating_point_range = [FloatingPointRange(from_value=0.1, to_value=60.0, step=0.0)]
                self.declare_parameter(name, default, desc)
            self.add_on_set_parameters_callback(
                lambda params: SetParametersResult(successful=False, reason="read-only after start")
                if any(x.name in _DESCRIPTIONS for x in params) else SetParametersResult(successful=True))
            self.settings = EmulatorSettings(**{n: self.get_parameter(n).value for n in _DESCRIPTIONS})
            self.emu, self.server = build(self.settings)
            self._clock0: float | None = None
            self._refused_prev = (0, 0)
            self.create_subscription(Float64, "/bihap/operator/hand_yaw", self._on_yaw, 10)
            self.create_subscription(PoseStamped, "/bihap/operator/hand_pose", self._on_pose, 10)
            if self.settings.clock == "lockstep":
                self.create_subscription(Clock, "/clock", self._on_clock, qos_profile_sensor_data)
            self.diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
            self.create_timer(1.0, self._diagnostics)
            self._DiagnosticArray, self._DiagnosticStatus, self._KeyValue = \
                DiagnosticArray, DiagnosticStatus, KeyValue
            self.server.start()

        def _on_yaw(self, msg) -> None:
            self.server.call(lambda emu, yaw: emu.set_hand_orientation(yaw), float(msg.data))

        def _on_pose(self, msg) -> None:
            o = msg.pose.orientation
            if not self.server.call(lambda emu, q: emu.set_hand_quaternion(q), (o.x, o.y, o.z, o.w)):
                self.get_logger().warning("hand pose rejected: quaternion without a finite, non-zero norm",
                                          throttle_duration_sec=1.0)

        def _on_clock(self, msg) -> None:
            t = msg.clock.sec + msg.clock.nanosec * 1e-9
            if self._clock0 is None:
                self._clock0 = t
            self.server.set_time(t - self._clock0)

        def _diagnostics(self) -> None:
            emu, ts = self.emu, self.server.transport.stats
            st = self._DiagnosticStatus()
            st.name = "bihap_device: device_emulator"
            st.hardware_id = self.server.transport.describe()
            link = self.server.sessions
            ok = self.server.running()
            refused = (link.stats.auth_failures, link.stats.rx_unauthenticated)
            new = (refused[0] - self._refused_prev[0], refused[1] - self._refused_prev[1])
            self._refused_prev = refused
            session = link.session
            who = ("no host" if session is None else
                   f"host peer {link.active} ({'authenticated' if session.authenticated else 'unauthenticated'})")
            st.level = self._DiagnosticStatus.OK if ok else self._DiagnosticStatus.ERROR
            st.message = f"running; session: {who}" if ok else f"pump stopped: {self.server.error!r}"
            if ok and any(new):
                st.level = self._DiagnosticStatus.WARN
                st.message += f"; refused {new[0]} handshakes and {new[1]} unauthenticated frames in the last second"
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
            }
            st.values = [self._KeyValue(key=k, value=str(v)) for k, v in values.items()]
            arr = self._DiagnosticArray()
            arr.header.stamp = self.get_clock().now().to_msg()
            arr.status = [st]
            self.diag.publish(arr)

        def close(self) -> None:
            self.server.stop()
            self.server.transport.close()

    rclpy.init(args=args)
    node = None
    try:
        node = EmulatorNode()
        print(node.server.transport.describe(), flush=True)
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, OSError, ParameterException) as exc:
        return exit_bad_parameters("device_emulator", exc, {"tcp_port": "[0, 65535]", "rendering_mode": "[0, 1]",
                                                            "session_timeout": "[0.1, 60.0]"})
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


def main(args: list[str] | None = None) -> int:
    """Entry point of ``device_emulator`` (see the module docstring)."""
    argv = sys.argv[1:] if args is None else list(args)
    if "--ros-args" in argv:
        return _run_ros(sys.argv if args is None else ["device_emulator", *argv])
    return _run_plain(_parse_cli(argv))


if __name__ == "__main__":
    sys.exit(main())
