"""SimpleFOC's ASCII Commander, both ends (rclpy-free): the host's command encoder and reply /
monitoring parser, and an emulated board that answers like the library does.

A stock SimpleFOC board (the "stock parts" configuration: no Bi-Hap firmware) runs a sketch
with ``Commander command(Serial)``, ``command.add('M', onMotor)`` where
``void onMotor(char* cmd){ command.motor(&motor, cmd); }``, ``motor.useMonitoring(Serial)``, and
``motor.loopFOC(); motor.move(); motor.monitor(); command.run();`` in ``loop()``. The wheel
runs SimpleFOC's velocity mode (``MotionControlType::velocity``, voltage torque control): the
host sends velocity targets, the board's ``PID_velocity`` turns them into the q-axis voltage.

Commands (one line each, ``\\n`` ends it; **at most 19 characters before it**: the library's
``MAX_COMMAND_LENGTH`` is 20 and it throws away a longer line):

========================  =======================================================
``M<value>``              velocity target, rad/s (velocity mode; ``M<v> <limit>`` also sets the
                          voltage limit). Reply ``Target: <v>``.
``MC1`` / ``MT0``         motion control type 1 = velocity (reply ``Motion:vel``); torque control
                          0 = voltage (reply ``Torque: volt``).
``ME1`` / ``ME0``         enable / disable the motor (reply ``Status: 1`` / ``Status: 0``).
``MVP`` ``MVI`` ``MVD``   velocity PID gains; ``MVR`` output ramp (V/s), ``MVL`` output limit (V),
``MVR`` ``MVL`` ``MVF``   ``MVF`` velocity low-pass Tf (s). Reply ``PID vel| P: <v>`` (``I``,
                          ``D``, ``ramp``, ``limit``, ``Tf``).
``MLU`` ``MLV`` ``MLC``   voltage / velocity / current limit. Reply ``Limits| volt: <v>`` (``vel``,
                          ``curr``).
``MMS<7 digits>``         monitored variables, bits target, Vq, Vd, Cq, Cd, velocity, angle.
                          Reply ``Monitor | <7 digits>``.
``MMD<n>``                monitor every n-th ``motor.monitor()`` call (library default 100).
                          Reply ``Monitor | downsample: <n>``.
``MMG<i>``                one variable now (0 target .. 5 velocity, 6 angle, 7 all).
========================  =======================================================

Without a value a command is a *get* (``MVP`` answers the present P). A line the library
cannot place answers ``err`` (``unknown cmd err`` for an unknown letter). Numbers are printed
with 3 decimals (``Commander::decimal_places``). In the default verbose mode
(``VerboseMode::user_friendly``) replies carry the labels above; with ``echo`` on (the third
``Commander`` argument) every received character is written back first, so the command line
itself precedes its reply. Monitoring lines are the monitored variables in that order, tab
separated, 4 decimals (``monitor_decimals``), ended by ``\\r\\n`` like every ``println``.

Sources (read, not copied): simplefoc/Arduino-FOC (GitHub, commit 7f9c45f)
``src/communication/Commander.cpp`` / ``Commander.h`` (command parsing, reply labels, echo,
``MAX_COMMAND_LENGTH`` 20, ``decimal_places`` 3, verbose modes), ``src/communication/commands.h``
(the command letters), ``src/common/base_classes/FOCMotor.cpp`` / ``FOCMotor.h``
(``monitor()``: order, tab separator, 4 decimals, ``_MON_*`` bits, default variables target,
Vq, velocity, angle, default downsample 100 (``defaults.h``)); and the documentation pages
https://docs.simplefoc.com/commander_motor, https://docs.simplefoc.com/commands_source,
https://docs.simplefoc.com/commander_target (target in velocity mode: ``M10`` or ``M10 2.5``).
"""

from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass, field

from .physics import FlywheelMotor, MotorParams
from .sensors import Encoder
from .simplefoc import LowPassFilter, PIDController

_log = logging.getLogger(__name__)

MAX_COMMAND_LENGTH = 20
"""The library's command buffer: a line of this many characters (end of line included) is lost."""

MON_TARGET, MON_VOLT_Q, MON_VOLT_D, MON_CURR_Q, MON_CURR_D, MON_VEL, MON_ANGLE = (1 << i for i in range(6, -1, -1))
MONITOR_NAMES = ("target", "voltage_q", "voltage_d", "current_q", "current_d", "velocity", "angle")
"""Monitored variables in the order ``monitor()`` prints them (bit 6 .. bit 0)."""
DEFAULT_MONITOR = MON_TARGET | MON_VOLT_Q | MON_VEL | MON_ANGLE

_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|nan|inf|-inf|ovf"
_REPLIES = [
    ("target", re.compile(rf"^Target: ({_NUMBER})$")),
    ("pid_vel", re.compile(rf"^PID vel\| (P|I|D|ramp|limit|Tf): ({_NUMBER})$")),
    ("limit", re.compile(rf"^Limits\| (volt|curr|vel): ({_NUMBER})$")),
    ("monitor_set", re.compile(r"^Monitor \| ([01]{7})$")),
    ("monitor_downsample", re.compile(r"^Monitor \| downsample: (\d+)$")),
    ("monitor_get", re.compile(rf"^Monitor \| (target|Vq|Vd|Cq|Cd|vel|angle): ({_NUMBER})$")),
    ("monitor_all", re.compile(rf"^Monitor \| all: ((?:{_NUMBER});(?:{_NUMBER});(?:{_NUMBER});(?:{_NUMBER});"
                               rf"(?:{_NUMBER});(?:{_NUMBER});(?:{_NUMBER}))$")),
    ("monitor_clear", re.compile(r"^Monitor \| clear$")),
    ("motion", re.compile(r"^Motion:(torque|vel|angle|vel open|angle open|angle nocascade|custom)$")),
    ("torque_type", re.compile(r"^Torque: (volt|dc curr|foc curr|est\. curr)$")),
    ("status", re.compile(r"^Status: ([01])$")),
    ("error", re.compile(r"^(?:.*\s)?err$")),
    ("info", re.compile(r"^MOT: .*$")),
]


def format_number(value: float, decimals: int = 3) -> str:
    """A float as the host sends it: fixed point, no exponent, no trailing zeros (``atof`` reads it back)."""
    if not math.isfinite(value):
        raise ValueError(f"not a finite number: {value}")
    text = f"{value:.{decimals}f}"
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def command_line(text: str, eol: str = "\n") -> bytes:
    """One command line; ValueError when the library would throw it away (too long, an end of line inside)."""
    if "\n" in text or "\r" in text or len(text) + len(eol) >= MAX_COMMAND_LENGTH + 1:
        raise ValueError(f"Commander line {text!r}: at most {MAX_COMMAND_LENGTH - 1} characters before the eol")
    return (text + eol).encode("ascii")


def monitor_bits(variables: int) -> str:
    """The 7 digits of ``MMS`` for a ``MON_*`` mask."""
    return "".join("1" if variables & (1 << (6 - i)) else "0" for i in range(7))


@dataclass(frozen=True)
class Reply:
    """One line from the board.

    kind: 'monitor' (a monitoring line: ``values`` by variable name), 'echo' (a command line
    echoed back), one of the reply kinds ('target', 'pid_vel', 'limit', 'monitor_set',
    'monitor_downsample', 'monitor_get', 'motion', 'torque_type', 'status', 'error', 'info'),
    or 'unparsed'. groups: the reply's captured fields. line: the text.
    """

    kind: str
    line: str
    groups: tuple[str, ...] = ()
    values: dict[str, float] = field(default_factory=dict)

    @property
    def number(self) -> float | None:
        """The reply's number (the last captured group), if it has one."""
        for g in reversed(self.groups):
            try:
                return float(g)
            except ValueError:
                continue
        return None


@dataclass
class ParserStats:
    """lines: complete lines. monitor: monitoring lines. replies: labelled replies. echoes.
    errors: ``err`` replies. unparsed: lines that fit nothing (logged). overlong: lines cut at
    256 characters without an end of line."""

    lines: int = 0
    monitor: int = 0
    replies: int = 0
    echoes: int = 0
    errors: int = 0
    unparsed: int = 0
    overlong: int = 0


class CommanderParser:
    """The board's byte stream -> :class:`Reply` lines (any chunking; never raises on input).

    monitor_variables: the ``MON_*`` mask the board monitors (what the host set with ``MMS``).
    """

    def __init__(self, monitor_variables: int = DEFAULT_MONITOR, max_line: int = 256) -> None:
        self.monitor_variables = monitor_variables
        self.max_line = max_line
        self.stats = ParserStats()
        self.sent: list[str] = []
        """Command lines sent and not yet echoed (for recognising echoes; the last 32)."""
        self.last_unparsed = ""
        self._buf = bytearray()

    def expect_echo(self, line: str) -> None:
        """Note a sent command (the board may echo it)."""
        self.sent = (self.sent + [line])[-32:]

    @property
    def names(self) -> list[str]:
        return [n for i, n in enumerate(MONITOR_NAMES) if self.monitor_variables & (1 << (6 - i))]

    def feed(self, data: bytes) -> list[Reply]:
        out: list[Reply] = []
        self._buf += data
        while True:
            cut = self._buf.find(b"\n")
            if cut < 0:
                if len(self._buf) > self.max_line:
                    self.stats.overlong += 1
                    self._unparsed(self._buf[:80].decode("ascii", "replace"), out)
                    self._buf.clear()
                break
            raw = bytes(self._buf[:cut])
            del self._buf[:cut + 1]
            line = raw.decode("ascii", "replace").strip("\r")
            if not line:
                continue
            self.stats.lines += 1
            out.append(self._classify(line, out))
        return [r for r in out if r is not None]

    def _unparsed(self, line: str, out: list) -> Reply:
        self.stats.unparsed += 1
        self.last_unparsed = line
        _log.warning("SimpleFOC: unparsed line %r", line)
        return Reply("unparsed", line)

    def _classify(self, line: str, out: list) -> Reply:
        if line in self.sent:
            self.sent.remove(line)
            self.stats.echoes += 1
            return Reply("echo", line)
        parts = line.split("\t")
        names = self.names
        if len(parts) == len(names) and names:
            try:
                values = [float(x) for x in parts]
            except ValueError:
                values = None
            if values is not None:
                self.stats.monitor += 1
                return Reply("monitor", line, values=dict(zip(names, values)))
        for kind, rx in _REPLIES:
            m = rx.match(line)
            if m:
                self.stats.replies += 1
                if kind == "error":
                    self.stats.errors += 1
                if kind == "monitor_set":
                    self.monitor_variables = int(m.group(1), 2)
                return Reply(kind, line, m.groups())
        return self._unparsed(line, out)


# ---------------------------------------------------------------------- emulated board


def _arduino_float(value: float, decimals: int) -> str:
    """Arduino ``Print::print(float, digits)``: 'nan', 'inf', 'ovf' beyond +-4294967040."""
    if math.isnan(value):
        return "nan"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if abs(value) > 4294967040.0:
        return "ovf"
    text = f"{value:.{decimals}f}"
    return text[1:] if text.startswith("-") and float(text) == 0.0 else text


@dataclass
class BoardOptions:
    """The emulated board's sketch: loop_rate Hz (``loopFOC`` + ``move`` + ``monitor`` + ``run``),
    echo (third ``Commander`` argument), the motor's initial settings (as a velocity example
    sketch sets them), and the plant."""

    loop_rate: float = 1000.0
    echo: bool = False
    vel_p: float = 0.2
    vel_i: float = 20.0
    vel_d: float = 0.0
    output_ramp: float = 1000.0
    voltage_limit: float = 6.0
    velocity_limit: float = 250.0
    lpf_tf: float = 0.01
    monitor_downsample: int = 100
    monitor_variables: int = DEFAULT_MONITOR
    encoder_bits: int = 14
    plant: MotorParams = field(default_factory=MotorParams)
    watchdog: float | None = None
    """Seconds without a command after which the sketch sets the target to 0 (None: a stock
    sketch, no watchdog; see README "With real parts" for the lines that add one)."""


class SimpleFocBoard:
    """A SimpleFOC board in velocity mode behind its Commander: bytes in, bytes out, in ticks.

    The motor loop is the library's velocity mode with voltage torque control:
    ``shaft_velocity = LPF_velocity(encoder velocity)``, ``voltage.q = PID_velocity(target -
    shaft_velocity)`` (the PID's limit is the voltage limit), the wheel driven by the plant of
    :mod:`bihap_device.physics`. The motor starts enabled, in velocity mode, target 0.
    """

    def __init__(self, options: BoardOptions | None = None) -> None:
        self.options = o = options or BoardOptions()
        self.dt = 1.0 / o.loop_rate
        self.motor = FlywheelMotor(o.plant)
        self.encoder = Encoder(o.encoder_bits)
        self.pid = PIDController(o.vel_p, o.vel_i, o.vel_d, o.output_ramp, o.voltage_limit)
        self.lpf = LowPassFilter(o.lpf_tf)
        self.voltage_limit = o.voltage_limit
        self.velocity_limit = o.velocity_limit
        self.current_limit = 2.0
        self.target = 0.0
        self.enabled = True
        self.controller = "vel"
        self.torque_controller = "volt"
        self.shaft_velocity = 0.0
        self.voltage_q = 0.0
        self.monitor_downsample = o.monitor_downsample
        self.monitor_variables = o.monitor_variables
        self.time = 0.0
        self.commands = 0
        self.last_command_time = 0.0
        self.watchdog_trips = 0
        self._monitor_cnt = 0
        self._rx = bytearray()
        self._line = bytearray()
        self._out = bytearray()

    # ---------------------------------------------------------------- I/O

    def receive(self, data: bytes) -> None:
        """Bytes from the host (read by ``command.run()`` at the next tick)."""
        self._rx += data

    def read(self) -> bytes:
        """Everything the board printed since the last read."""
        out = bytes(self._out)
        self._out.clear()
        return out

    def _println(self, text: str) -> None:
        self._out += text.encode("ascii") + b"\r\n"

    # ---------------------------------------------------------------- time

    def advance_to(self, t: float) -> None:
        """Run loop iterations until the board's clock reaches ``t`` s."""
        while self.time + self.dt <= t + 1e-12:
            self.tick()

    def tick(self) -> None:
        """One ``loop()``: loopFOC + move, monitor, command.run (and a sketch watchdog if set)."""
        dt = self.dt
        raw = self.encoder.velocity(self.motor.angle, dt)
        self.shaft_velocity = self.lpf(raw, dt)
        if self.enabled:
            # velocity mode: the target is the PID's set point as is (velocity_limit bounds angle mode only)
            self.voltage_q = self.pid(self.target - self.shaft_velocity, dt)
        else:
            self.voltage_q = 0.0
        self.motor.step(self.voltage_q, dt)
        self.time += dt
        self._monitor()
        self._run_commander()
        wd = self.options.watchdog
        if wd is not None and self.time - self.last_command_time > wd and self.target != 0.0:
            self.target = 0.0
            self.watchdog_trips += 1

    def _monitor(self) -> None:
        if not self.monitor_downsample:
            return
        self._monitor_cnt += 1
        if self._monitor_cnt < self.monitor_downsample:
            return
        self._monitor_cnt = 0
        values = (self.target, self.voltage_q, 0.0, 0.0, 0.0, self.shaft_velocity, self.motor.angle)
        parts = [_arduino_float(v, 4) for i, v in enumerate(values) if self.monitor_variables & (1 << (6 - i))]
        if parts:
            self._println("\t".join(parts))

    def _run_commander(self) -> None:
        while self._rx:
            ch = self._rx[0]
            del self._rx[0]
            if self.options.echo:
                self._out.append(ch)
            if ch in (0x0A, 0x0D):  # Commander::isSentinel: the eol, and '\r' too
                line = bytes(self._line)
                self._line.clear()
                self._dispatch(line.decode("ascii", "replace"))
                continue
            self._line.append(ch)
            if len(self._line) >= MAX_COMMAND_LENGTH:  # the library resets an over-long buffer
                self._line.clear()

    # ---------------------------------------------------------------- Commander

    def _dispatch(self, line: str) -> None:
        if not line:
            return  # the library runs an empty command: nothing registered for '\0'
        if line[0] != "M":
            return  # no callback registered for this id: the library prints nothing
        self.commands += 1
        self.last_command_time = self.time
        self._motor(line[1:])

    @staticmethod
    def _value(text: str) -> float | None:
        """``atof`` of ``text``, None when empty (a get)."""
        if not text:
            return None
        m = re.match(r"\s*[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?", text)
        return float(m.group(0)) if m else 0.0

    def _motor(self, cmd: str) -> None:
        f = lambda v: _arduino_float(v, 3)  # Commander::decimal_places
        if not cmd or cmd[0].isdigit() or cmd[0] in "-+.":
            if not cmd:
                return  # target get: printed only in machine-readable mode
            values = cmd.split(" ")
            self.target = self._value(values[0]) or 0.0
            if len(values) > 1 and values[1]:
                self.voltage_limit = self._value(values[1]) or 0.0
                self.pid.limit = self.voltage_limit
            self._println(f"Target: {f(self.target)}")
            return
        c, sub = cmd[0], cmd[1:2]
        if c == "V":
            names = {"P": "P", "I": "I", "D": "D", "R": "ramp", "L": "limit", "F": "Tf"}
            if sub not in names:
                self._println("PID vel| err")
                return
            v = self._value(cmd[2:])
            attr = {"P": "P", "I": "I", "D": "D", "R": "output_ramp", "L": "limit"}.get(sub)
            if sub == "F":
                if v is not None:
                    self.lpf.Tf = v
                self._println(f"PID vel| Tf: {f(self.lpf.Tf)}")
                return
            if v is not None:
                setattr(self.pid, attr, v)
            self._println(f"PID vel| {names[sub]}: {f(getattr(self.pid, attr))}")
        elif c == "L":
            v = self._value(cmd[2:])
            if sub == "U":
                if v is not None:
                    self.voltage_limit = v
                    self.pid.limit = v
                self._println(f"Limits| volt: {f(self.voltage_limit)}")
            elif sub == "V":
                if v is not None:
                    self.velocity_limit = v
                self._println(f"Limits| vel: {f(self.velocity_limit)}")
            elif sub == "C":
                if v is not None:
                    self.current_limit = v
                self._println(f"Limits| curr: {f(self.current_limit)}")
            else:
                self._println("Limits| err")
        elif c == "M":
            rest = cmd[2:]
            if sub == "S":
                if rest:
                    bits = 0
                    for i, ch in enumerate(rest[:7]):
                        bits |= (ord(ch) - 48) << (6 - i)
                    self.monitor_variables = bits & 0x7F
                self._println(f"Monitor | {monitor_bits(self.monitor_variables)}")
            elif sub == "D":
                if rest:
                    self.monitor_downsample = int(self._value(rest) or 0)
                self._println(f"Monitor | downsample: {self.monitor_downsample}")
            elif sub == "C":
                self.monitor_variables = 0
                self._println("Monitor | clear")
            elif sub == "G":
                labels = ("target", "Vq", "Vd", "Cq", "Cd", "vel", "angle")
                values = (self.target, self.voltage_q, 0.0, 0.0, 0.0, self.shaft_velocity, self.motor.angle)
                i = int(self._value(rest) or 0)
                if 0 <= i < 7:
                    self._println(f"Monitor | {labels[i]}: {f(values[i])}")
                elif i == 7:
                    self._println("Monitor | all: " + ";".join(f(v) for v in values))
                else:
                    self._println("Monitor | err")
            else:
                self._println("Monitor | err")
        elif c == "C":
            v = self._value(cmd[1:])
            if v is not None and 0 <= int(v) < 7:
                self.controller = ("torque", "vel", "angle", "vel open", "angle open", "angle nocascade",
                                   "custom")[int(v)]
            self._println(f"Motion:{self.controller}")
        elif c == "T":
            v = self._value(cmd[1:])
            if v is not None and 0 <= int(v) < 4:
                self.torque_controller = ("volt", "dc curr", "foc curr", "est. curr")[int(v)]
            self._println(f"Torque: {self.torque_controller}")
        elif c == "E":
            v = self._value(cmd[1:])
            if v is not None:
                self.enabled = bool(int(v))
                if not self.enabled:
                    self.pid.reset()
            self._println(f"Status: {int(self.enabled)}")
        else:
            self._println("unknown cmd err")
