"""Parameters of the device nodes (rclpy-free): one table per node and the pure functions that
turn the parameter values into the cores' configurations.

- ``device_bridge``: :data:`BRIDGE_PARAMETERS` -> :func:`bridge_config` (a validated
  :class:`~bihap_device.bridge_core.BridgeConfig`, its :func:`firmware_config` included).
  Units: s, N*m, N*m/s, Hz, V, V/s, rad/s.
- ``device_emulator``: :data:`EMULATOR_PARAMETERS` (the same names as its CLI flags, with
  underscores) -> :func:`emulator_settings` (:class:`EmulatorSettings`).

Bad values raise ValueError naming the parameter; the node turns that into the one stderr line
and exit 2 (:func:`bihap_common.node_main.run_node`).
"""

from __future__ import annotations

import ipaddress
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from bihap_common.params import Param

from . import protocol as p
from .bridge_core import BridgeConfig
from .emulator import FIRMWARE_RATE_HZ, ticks_per_sample
from .firmware import DEFAULT_GAINS, HARD_LIMITS, ConfigRejected, FirmwareConfig
from .simplefoc_link import SimpleFocConfig
from .stock_bridge_core import StockConfig

__all__ = ["BRIDGE_PARAMETERS", "EMULATOR_PARAMETERS", "EmulatorSettings", "bridge_config", "check_transport",
           "emulator_settings", "firmware_config", "stock_config"]

_MAX = {name: float(f"{v:.6g}") for name, v in HARD_LIMITS.maximum.items()}  # 0.2, not 0.2000000030
#: The firmware defaults (one set: bihap_device.protocol.Config, via FirmwareConfig).
_FW = FirmwareConfig()
_MIN = {name: float(f"{v:.6g}") for name, v in HARD_LIMITS.minimum.items()}

# ------------------------------------------------------------------ device_bridge

STATE_RATE_DEFAULT = 25.0
"""Default most /bihap/device/state per second (Hz): the rate its readers use it at (the feedback
node's momentum budget and the operator station run on 25 Hz poses). Each message costs the
bridge's link thread ~0.3 ms of CPU on a loaded 2-core machine (a DeviceState publish is ~45 us
warm), so the device's 100 Hz motor reports, all published, were ~3 % of a core; a reader that
needs more (the device-torque experiment's wheel centring) sets ``state_rate``."""

BRIDGE_PARAMETERS: tuple[Param, ...] = (
    Param("url", "/tmp/bihap_device",
          "device link for serial_for_url: /dev/ttyUSB0, a pty path or symlink, socket://HOST:PORT, loop://",
          read_only=True),
    Param("baudrate", 921600, "serial baud rate (real UARTs only)", 1200, 12000000, read_only=True),
    Param("torque_limit", 0.05, "host-side |torque| limit forwarded to the device (N*m)", 0.0, _MAX["torque_limit"]),
    Param("torque_rate_limit", 100.0,
          "host-side torque slew limit (N*m/s; 100: a full +-0.05 N*m reversal in 1 ms, "
          "the motor's electrical time constant L/R = 0.4 ms; the firmware's output_ramp is the "
          "device's own slew protection, see bihap_device/README.md)", 0.0, 1000.0),
    Param("max_vibration_frequency", 400.0, "vibration frequency clamp (Hz)", 1.0, 1000.0),
    Param("keepalive_period", 0.05,
          "ping period; must stay below the device watchdog 0.2 s (s)", 0.005, 0.19, read_only=True),
    Param("link_timeout", 0.5, "device silence that counts as link loss (s)", 0.05, 10.0, read_only=True),
    Param("handshake_timeout", 1.0,
          "longest wait for the device's announce and handshake answers before the port "
          "is reopened (s)", 0.05, 30.0, read_only=True),
    Param("device_id", "", "the device to talk to (its handshake id); '' = any Bi-Hap device", read_only=True),
    Param("key_file", "",
          "shared key file (hex or raw bytes, chmod 600) for an authenticated link; '' = none "
          "(then only devices that need no key)", read_only=True),
    Param("command_timeout", 0.5,
          "age after which the last feedback command is replaced by zero (s)", 0.01, 60.0, read_only=True),
    Param("backoff_initial", 0.05, "first reconnect delay (s)", 0.001, 10.0, read_only=True),
    Param("backoff_max", 1.0, "longest reconnect delay (s)", 0.001, 60.0, read_only=True),
    Param("calibration_time", 1.0,
          "gyro-bias calibration at rest when no fused orientation (s)", 0.05, 60.0, read_only=True),
    Param("send_config", True, "send the firmware configuration below at every (re)connection"),
    Param("rendering_mode", 0, "0: velocity PID (paper), 1: model feed-forward + PID correction", 0, 1),
    Param("pid_gains_velocity_pid", list(DEFAULT_GAINS[0]), "velocity PID [P V/(rad/s), I V/rad, D V*s/rad], mode 0"),
    Param("pid_gains_feedforward", list(DEFAULT_GAINS[1]), "correction PID [P, I, D], mode 1"),
    # firmware values: ranges = the firmware's hard limits (compared in float32 on both ends)
    Param("voltage_limit", _FW.voltage_limit,
          "firmware phase-voltage limit (V)", _MIN["voltage_limit"], _MAX["voltage_limit"]),
    Param("output_ramp", _FW.output_ramp, "firmware PID output ramp (V/s)", _MIN["output_ramp"], _MAX["output_ramp"]),
    Param("lpf_tf", _FW.lpf_tf, "firmware velocity low-pass time constant (s)", _MIN["lpf_tf"], _MAX["lpf_tf"]),
    Param("device_torque_limit", _FW.torque_limit,
          "firmware torque clamp (N*m)", _MIN["torque_limit"], _MAX["torque_limit"]),
    Param("speed_limit", _FW.speed_limit,
          "firmware flywheel speed-target limit (rad/s)", _MIN["speed_limit"], _MAX["speed_limit"]),
    Param("washout_tau", _FW.washout_tau,
          "firmware momentum desaturation time constant (s)", _MIN["washout_tau"], _MAX["washout_tau"]),
    Param("washout_deadband", _FW.washout_deadband,
          "flywheel speed below which no desaturation acts (rad/s)",
          _MIN["washout_deadband"], _MAX["washout_deadband"]),
    Param("frame_id", "bihap_device", "frame of the IMU and torque-sensor messages", read_only=True),
    Param("target_frame_id", "bihap_device_origin",
          "fixed frame of /bihap/end_effect_target and the IMU orientation", read_only=True),
    Param("state_rate", STATE_RATE_DEFAULT, "most /bihap/device/state per second (Hz); driven by the device's "
          "motor reports, 20 Hz keep-alive while it is silent", 1.0, 1000.0, read_only=True),
    # the tethered "stock parts" configuration: a GY-95T and a stock SimpleFOC board on two ports
    Param("transport", "bihap",
          "'bihap': a Bi-Hap device on url (the wire protocol); 'stock': a GY-95T on imu_url and a "
          "SimpleFOC board on motor_url", read_only=True, allowed="'bihap' or 'stock'"),
    Param("imu_url", "/dev/ttyUSB0", "transport 'stock': the GY-95T's serial port (or a pty)", read_only=True),
    Param("imu_baudrate", 115200, "transport 'stock': the GY-95T's baud rate", 1200, 12000000, read_only=True),
    Param("imu_rate", 200.0, "transport 'stock': GY-95T output rate commanded at connection (10, 50, 100, 200 Hz)",
          10.0, 200.0, read_only=True),
    Param("motor_url", "/dev/ttyACM0", "transport 'stock': the SimpleFOC board's serial port (or a pty)",
          read_only=True),
    Param("motor_baudrate", 115200, "transport 'stock': the SimpleFOC board's baud rate", 1200, 12000000,
          read_only=True),
)


_GAIN_FIELDS = ("vel_p", "vel_i", "vel_d")
_PARAM_OF_FIELD = {"mode": "rendering_mode", "torque_limit": "device_torque_limit"}


def firmware_config(values: dict) -> FirmwareConfig:
    """The FirmwareConfig that the parameter ``values`` describe, validated against the
    firmware's hard limits exactly as the device will (ValueError naming the parameter)."""
    mode = int(values["rendering_mode"])
    for name in ("pid_gains_velocity_pid", "pid_gains_feedforward"):  # both, so a later switch is valid
        g = list(values[name])
        allowed = ", ".join(f"{_MIN[f]:g}..{_MAX[f]:g}" for f in _GAIN_FIELDS)
        if len(g) != 3:
            raise ValueError(f"{name} = {g}: needs [P, I, D] within [{allowed}]")
        try:
            FirmwareConfig(**dict(zip(_GAIN_FIELDS, (float(x) for x in g)))).validate()
        except ConfigRejected as exc:
            raise ValueError(f"{name} = {g}: {exc}") from None
    gains = values["pid_gains_feedforward" if mode == p.MODE_FEEDFORWARD else "pid_gains_velocity_pid"]
    cfg = FirmwareConfig(mode=mode, vel_p=float(gains[0]), vel_i=float(gains[1]), vel_d=float(gains[2]),
                         voltage_limit=float(values["voltage_limit"]), output_ramp=float(values["output_ramp"]),
                         lpf_tf=float(values["lpf_tf"]), torque_limit=float(values["device_torque_limit"]),
                         speed_limit=float(values["speed_limit"]), washout_tau=float(values["washout_tau"]),
                         washout_deadband=float(values["washout_deadband"]))
    try:
        cfg.validate()
    except ConfigRejected as exc:
        raise ValueError(f"{_PARAM_OF_FIELD.get(exc.field, exc.field)}: {exc}") from None
    return cfg


def bridge_config(values: dict, key: bytes | None = None) -> BridgeConfig:
    """The BridgeConfig that the parameter ``values`` describe (validated); ``key`` from ``key_file``."""
    cfg = BridgeConfig(
        url=str(values["url"]), baudrate=int(values["baudrate"]), torque_limit=float(values["torque_limit"]),
        torque_rate_limit=float(values["torque_rate_limit"]),
        max_vibration_frequency=float(values["max_vibration_frequency"]),
        keepalive_period=float(values["keepalive_period"]), link_timeout=float(values["link_timeout"]),
        command_timeout=float(values["command_timeout"]), backoff_initial=float(values["backoff_initial"]),
        backoff_max=float(values["backoff_max"]), send_config=bool(values["send_config"]),
        device_config=firmware_config(values), calibration_time=float(values["calibration_time"]),
        device_id=str(values["device_id"]), key=key, handshake_timeout=float(values["handshake_timeout"]))
    cfg.validate()
    return cfg


def stock_config(values: dict) -> StockConfig:
    """The StockConfig (transport 'stock') that the parameter ``values`` describe (validated): the
    firmware values (gains, limits, washout) go to the host's torque -> velocity path and the board."""
    fw = firmware_config(values)
    motor = SimpleFocConfig(url=str(values["motor_url"]), baudrate=int(values["motor_baudrate"]),
                            torque_limit=fw.torque_limit, speed_limit=fw.speed_limit, washout_tau=fw.washout_tau,
                            washout_deadband=fw.washout_deadband, command_timeout=float(values["command_timeout"]),
                            vel_p=fw.vel_p, vel_i=fw.vel_i, vel_d=fw.vel_d, output_ramp=fw.output_ramp,
                            lpf_tf=fw.lpf_tf, voltage_limit=fw.voltage_limit,
                            backoff_initial=float(values["backoff_initial"]), backoff_max=float(values["backoff_max"]))
    cfg = StockConfig(imu_url=str(values["imu_url"]), imu_baudrate=int(values["imu_baudrate"]),
                      imu_rate=float(values["imu_rate"]), motor=motor, torque_limit=float(values["torque_limit"]),
                      torque_rate_limit=float(values["torque_rate_limit"]),
                      max_vibration_frequency=float(values["max_vibration_frequency"]),
                      link_timeout=float(values["link_timeout"]), calibration_time=float(values["calibration_time"]))
    cfg.validate()
    return cfg


def check_transport(values: dict) -> str:
    """The transport parameter, checked ('bihap' | 'stock')."""
    transport = str(values["transport"])
    if transport not in ("bihap", "stock"):
        raise ValueError(f"transport = {transport!r}: allowed 'bihap' or 'stock'")
    return transport


# ------------------------------------------------------------------ device_emulator


@dataclass
class EmulatorSettings:
    """Settings shared by the CLI flags and the ROS parameters (same names).

    transport: 'pty' | 'tcp'. tcp_host / tcp_port: TCP listen address (port 0 = any free).
    pty_link: symlink made to point at the pty ('' = none). pty_path_file: file the pty
    path is written to ('' = none). clock: 'realtime' | 'lockstep' (lockstep needs ROS).
    seed: noise seed. torque_sensor: emit rig torque-sensor samples. torque_sensor_rate: their
    rate (Hz, default the rig's 500). imu_rate: the IMU's sample rate (Hz, default the GY-95T's
    200). Both must divide the 1 kHz firmware rate: a sample lands on every ``1000 / rate``-th
    tick, the last one of a lockstep step on the step's end.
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
    torque_sensor_rate: float = 500.0
    imu_rate: float = 200.0
    imu_fused: bool = True
    rendering_mode: int = 0
    device_id: str = "bihap-emulator"
    key_file: str = ""
    session_timeout: float = 1.0
    plant: str = "default"
    link_delay: float = 0.0
    link_jitter: float = 0.0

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
        for name in STREAM_RATES:
            r = getattr(self, name)
            try:
                ticks_per_sample(r)
            except ValueError:
                raise ValueError(f"{name} = {r}: must divide the firmware's {FIRMWARE_RATE_HZ:g} Hz "
                                 "(1 .. 1000 Hz, e.g. 500, 250, 200, 100, 25)") from None
        if self.plant not in PLANTS:
            raise ValueError(f"plant = {self.plant!r}: allowed {' or '.join(map(repr, PLANTS))}")
        for name in ("link_delay", "link_jitter"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f"{name} = {v}: outside the allowed range [0, 1] s")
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
    "torque_sensor": "emit the test rig's torque-sensor samples",
    "torque_sensor_rate": "torque-sensor sample rate (Hz; the rig's 500 by default; must divide the 1 kHz firmware)",
    "imu_rate": "IMU sample rate (Hz; the GY-95T's 200 by default; must divide the 1 kHz firmware)",
    "imu_fused": "send the IMU's on-board fused quaternion (else raw gyro/accel only)",
    "rendering_mode": "firmware rendering mode at boot: 0 velocity PID (paper), 1 feed-forward",
    "device_id": "the id this device answers the handshake with (printable ASCII, <= 16 bytes)",
    "key_file": "shared key file (hex or raw, chmod 600); '' = an unauthenticated device (loopback TCP or pty)",
    "session_timeout": "host silence that ends its session (s)",
    "plant": "emulated motor: 'default' (assumed 2804 gimbal motor) or 'paper' (fitted to the paper's Tables IV/V, "
             "bihap_device.calibration)",
    "link_delay": "one-way host -> device delay of the emulated link (s; 0 = a wire; the paper's Wi-Fi: "
                  "bihap_device.calibration.WIFI_DELAY_S + WIFI_JITTER_S)",
    "link_jitter": "mean exponential extra delay of the emulated link, in order (s)",
}
#: emulated plants (EmulatorSettings.plant)
PLANTS = ("default", "paper")
#: the EmulatorSettings that are a stream's sample rate (Hz; each must divide FIRMWARE_RATE_HZ)
STREAM_RATES = ("torque_sensor_rate", "imu_rate")



EMULATOR_PARAMETERS: tuple[Param, ...] = tuple(
    Param(name, getattr(EmulatorSettings(), name), text, read_only=True,
          **({"min": 0, "max": 65535} if name == "tcp_port" else
             {"min": 0, "max": 1} if name == "rendering_mode" else
             {"min": 0.1, "max": 60.0, "allowed": "[0.1, 60.0]"} if name == "session_timeout" else
             {"min": 0.0, "max": 1.0} if name in ("link_delay", "link_jitter") else
             {"min": 1.0, "max": FIRMWARE_RATE_HZ} if name in STREAM_RATES else
             {"allowed": " or ".join(PLANTS)} if name == "plant" else {}))
    for name, text in _DESCRIPTIONS.items())


def emulator_settings(values: Mapping[str, Any]) -> EmulatorSettings:
    """The validated :class:`EmulatorSettings` of the parameter ``values`` (name -> value)."""
    settings = EmulatorSettings(**{p.name: values[p.name] for p in EMULATOR_PARAMETERS})
    settings.validate()
    return settings
