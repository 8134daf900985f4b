"""Byte link to the device over ``serial.serial_for_url`` (rclpy-free).

One code path for every transport pyserial opens: a serial port (``/dev/ttyUSB0``), the
emulator's pty (its path or a symlink to it), ``socket://HOST:PORT`` (Wi-Fi TCP; Nagle is
switched off after connecting) and ``loop://``.

A reader thread owns the port: it (re)opens it with exponential backoff, reads whatever
arrives and hands it to ``on_bytes``; any I/O error, EOF or :meth:`SerialLink.drop`
closes the port and the thread reconnects. The link never raises into its user.

A path is resolved (symlinks followed) once per connection, when the port is opened;
:attr:`SerialLink.resolved` names what this connection opened. The link itself sends
nothing: an open port is not a device (the bridge speaks only after the device did).
"""

from __future__ import annotations

import fcntl
import logging
import os
import select
import socket
import struct
import termios
import threading
import time
from dataclasses import dataclass
from typing import Callable

import serial

_log = logging.getLogger(__name__)


@dataclass
class LinkStats:
    """Counters of a :class:`SerialLink`.

    connects: successful opens. disconnects: losses after a successful open.
    open_failures: failed open attempts. bytes_rx / bytes_tx: payload bytes.
    write_failures: writes that failed or were refused because the link was down.
    bytes_skipped / skips: stale input discarded unread because the reader fell behind.
    """

    bytes_skipped: int = 0
    skips: int = 0
    connects: int = 0
    disconnects: int = 0
    open_failures: int = 0
    bytes_rx: int = 0
    bytes_tx: int = 0
    write_failures: int = 0


def _socket_of(port: serial.SerialBase) -> socket.socket | None:
    sock = getattr(port, "_socket", None)  # pyserial's socket:// handler keeps it here
    return sock if isinstance(sock, socket.socket) else None


def _disable_nagle(port: serial.SerialBase) -> None:
    sock = _socket_of(port)
    if sock is not None:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)


def _waiting(port: serial.SerialBase) -> int:
    """Bytes ready to read. (pyserial's socket:// ``in_waiting`` says only 0 or 1, so a reader
    trusting it reads a TCP stream one byte per call: FIONREAD gives the real count.)"""
    sock = _socket_of(port)
    if sock is None:
        return port.in_waiting
    return struct.unpack("i", fcntl.ioctl(sock.fileno(), termios.FIONREAD, b"\0\0\0\0"))[0]


def stale_link(path: str) -> bool:
    """True for a symlink made by an emulator that is gone: ``<path>.lock`` exists and nobody
    holds its lock (the emulator holds it while it lives; the kernel drops it on any death)."""
    if not os.path.islink(path):
        return False
    try:
        fd = os.open(f"{path}.lock", os.O_RDONLY)
    except OSError:
        return False  # not an emulator's link (socat, udev): nothing to tell
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return False  # held: the emulator lives
    finally:
        os.close(fd)  # (releases the probe's lock, if it got one)
    return True


READ_CHUNK = 65536
"""Most bytes one read takes (one read takes everything that is there, up to this)."""


def _plain_fd(port: serial.SerialBase) -> int | None:
    """The file descriptor of a port that is one (a serial port, a pty); None for a socket
    (``socket://``: pyserial's ``write`` sends all of it) or a port without one (``loop://``)."""
    if _socket_of(port) is not None:
        return None
    fd = getattr(port, "fd", None)
    return fd if isinstance(fd, int) and fd >= 0 else None


class _Reader:
    """One wake and one system call per read burst on a port's file descriptor.

    pyserial's ``read`` is a Python loop (a ``select`` on the port and an abort pipe, a
    ``Timeout`` object, ``os.read`` until ``size`` bytes), and asking ``in_waiting`` first is an
    ``ioctl`` more: on an idle machine, with the device's ~600 separate writes a second, that was
    most of the bridge's link thread. Here a ``poll`` registered once waits for input and one
    ``os.read`` / ``recv`` takes all of it. Ports without a file descriptor (``loop://``) fall
    back to pyserial's ``read``.
    """

    def __init__(self, port: serial.SerialBase) -> None:
        self.port = port
        self.sock = _socket_of(port)
        fd = self.sock.fileno() if self.sock is not None else getattr(port, "fd", None)
        self.fd: int | None = fd if isinstance(fd, int) and fd >= 0 else None
        self.timeout_ms = int(1000 * (port.timeout if port.timeout is not None else 0.02))
        self._poll = None
        if self.fd is not None:
            self._poll = select.poll()
            self._poll.register(self.fd, select.POLLIN | select.POLLPRI)

    def read(self, limit: int = READ_CHUNK) -> bytes:
        """Up to ``limit`` bytes: what is there, else what arrives within the port's timeout
        (b"" when nothing did). Raises ``serial.SerialException`` / ``OSError`` on a lost port."""
        if self._poll is None:
            return self.port.read(max(1, min(self.port.in_waiting, limit)))
        if not self._poll.poll(self.timeout_ms):
            return b""
        try:
            data = self.sock.recv(limit) if self.sock is not None else os.read(self.fd, limit)
        except BlockingIOError:
            return b""  # woken without data (a signal, a spurious wake)
        if not data:
            raise serial.SerialException("the other end closed the link (EOF)")
        return data

    def waiting(self) -> int:
        """Bytes still unread."""
        return _waiting(self.port)


class SerialLink:
    """Self-healing byte link.

    Args:
        url: anything ``serial.serial_for_url`` opens; a filesystem path is resolved
            (symlinks followed) once per connection attempt, so a restarted emulator's new
            pty is found, and one connection never changes port under its user.
        on_bytes: called from the reader thread with each chunk received.
        on_state: called from the reader thread with True after connecting, False after a loss.
        on_connect: returns bytes to send right after each (re)connection (e.g. a Config).
        baudrate: for real serial ports (ignored by pty/socket/loop).
        backoff_initial / backoff_max: reconnect delay, doubling from initial up to max, s.
        read_timeout: how long one read blocks, s (bounds stop() latency).
        max_backlog: when more than this many bytes wait unread (the reader fell behind: a
            starved process, a TCP buffer filling), all but the newest ``keep_backlog`` are
            discarded and ``on_skip(n)`` is called: a real-time link serves fresh data, not
            seconds-old data (None: never skip).
    """

    def __init__(self, url: str, *, on_bytes: Callable[[bytes], None],
                 on_state: Callable[[bool], None] | None = None,
                 on_connect: Callable[[], bytes] | None = None, baudrate: int = 921600,
                 backoff_initial: float = 0.05, backoff_max: float = 1.0,
                 read_timeout: float = 0.02, max_backlog: int | None = None, keep_backlog: int = 1024,
                 on_skip: Callable[[int], None] | None = None) -> None:
        if backoff_initial <= 0 or backoff_max < backoff_initial or read_timeout <= 0:
            raise ValueError("need 0 < backoff_initial <= backoff_max and read_timeout > 0")
        self.url = url
        self.baudrate = baudrate
        self.backoff_initial = backoff_initial
        self.backoff_max = backoff_max
        self.read_timeout = read_timeout
        self._on_bytes = on_bytes
        self._on_state = on_state
        self._on_connect = on_connect
        self.max_backlog, self.keep_backlog, self._on_skip = max_backlog, keep_backlog, on_skip
        self.stats = LinkStats()
        self.last_error: str = ""
        self.last_error_time = float("-inf")
        """``time.monotonic()`` of :attr:`last_error`."""
        self.resolved: str = ""
        """What the present (or last) connection opened: the resolved path, or the URL."""
        self._port: serial.SerialBase | None = None
        self._write_fd: int | None = None  # the port's own file descriptor (serial port, pty), else None
        self._write_lock = threading.Lock()
        self._stop = threading.Event()
        self._drop = threading.Event()
        self._retry_after: float | None = None
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ public

    @property
    def connected(self) -> bool:
        """True while the port is open."""
        return self._port is not None

    def start(self) -> None:
        """Start the reader thread (idempotent)."""
        if self._thread is None or not self._thread.is_alive():
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="bihap-link", daemon=True)
            self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the thread and close the port."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
        self._close()

    def drop(self, retry_after: float | None = None) -> None:
        """Declare the link lost (e.g. the device went silent): close and reconnect, after
        ``retry_after`` s instead of ``backoff_initial`` when given (e.g. a refused handshake)."""
        self._retry_after = retry_after
        self._drop.set()

    def write(self, data: bytes) -> bool:
        """Send ``data``; False (counted) when the link is down or the write failed."""
        with self._write_lock:
            port = self._port
            if port is None:
                self.stats.write_failures += 1
                return False
            try:
                self._write(port, data)
            except (serial.SerialException, OSError, ValueError) as exc:
                self.stats.write_failures += 1
                self._error(f"write to {self.resolved}: {exc}")
                self._drop.set()
                return False
            self.stats.bytes_tx += len(data)
            return True

    def _write(self, port: serial.SerialBase, data: bytes) -> None:
        """One ``os.write`` on the port's descriptor when it takes everything (a command frame
        always fits the driver's buffer); pyserial's ``write`` for the rest, or for ports without
        one (sockets, ``loop://``). pyserial's posix ``write`` also waits in a ``select`` for the
        descriptor to become writable again *after* every write that succeeded, and builds a
        ``Timeout`` object: ~10 us per frame on the torque-command path (issue 18)."""
        fd = self._write_fd
        if fd is not None:
            try:
                n = os.write(fd, data)
            except BlockingIOError:  # the driver's buffer is full: pyserial waits for room
                n = 0
            if n == len(data):
                return
            data = data[n:]
        port.write(data)

    # ------------------------------------------------------------------ thread

    def _error(self, text: str) -> None:
        self.last_error, self.last_error_time = text, time.monotonic()

    def _resolve(self) -> str:
        if "://" in self.url:
            return self.url
        return os.path.realpath(self.url)

    def _open(self) -> serial.SerialBase:
        target = self._resolve()
        shown = target if target == self.url else f"{self.url} -> {target}"
        if "://" not in self.url and stale_link(self.url):
            raise serial.SerialException(f"stale pty link {shown}: the emulator that made it is gone "
                                         f"(nobody holds {self.url}.lock); not opening what now has that number")
        try:
            port = serial.serial_for_url(target, baudrate=self.baudrate,
                                         timeout=self.read_timeout, write_timeout=0.5)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise serial.SerialException(f"open {shown}: {exc}") from exc
        self.resolved = shown
        if self.url.startswith("socket://"):
            _disable_nagle(port)
        try:
            port.reset_input_buffer()  # stale bytes from before this connection
        except (serial.SerialException, OSError):
            pass
        return port

    def _close(self) -> None:
        with self._write_lock:
            port, self._port, self._write_fd = self._port, None, None
        if port is not None:
            try:
                port.close()
            except (serial.SerialException, OSError):
                pass

    def _run(self) -> None:
        delay = self.backoff_initial
        while not self._stop.is_set():
            try:
                port = self._open()
            except (serial.SerialException, OSError, ValueError) as exc:
                self.stats.open_failures += 1
                self._error(str(exc))
                self._stop.wait(delay)
                delay = min(delay * 2.0, self.backoff_max)
                continue
            delay = self.backoff_initial
            self._drop.clear()
            with self._write_lock:
                self._port, self._write_fd = port, _plain_fd(port)
            self.stats.connects += 1
            if self._on_connect is not None:
                hello = self._safe(self._on_connect)
                if hello:
                    self.write(hello)
            if self._on_state is not None:
                self._safe(self._on_state, True)
            self._read_until_lost(port)
            self._close()
            self.stats.disconnects += 1
            if self._on_state is not None:
                self._safe(self._on_state, False)
            if not self._stop.is_set():
                wait, self._retry_after = self._retry_after, None
                self._stop.wait(self.backoff_initial if wait is None else wait)

    def _read_until_lost(self, port: serial.SerialBase) -> None:
        reader = _Reader(port)
        while not (self._stop.is_set() or self._drop.is_set()):
            try:
                data = reader.read()
                if data and self.max_backlog is not None and len(data) > self.max_backlog:
                    data = self._skip_backlog(reader, data)
            except (serial.SerialException, OSError, TypeError, ValueError) as exc:
                self._error(f"read from {self.resolved}: {exc}")
                return
            if data:
                self.stats.bytes_rx += len(data)
                self._safe(self._on_bytes, data)

    def _skip_backlog(self, reader: _Reader, data: bytes) -> bytes:
        """The reader fell behind (one read took more than ``max_backlog`` bytes): discard all
        but the newest ``keep_backlog`` bytes, reading on while more is queued; returns them."""
        total, tail = len(data), data[-self.keep_backlog:] if self.keep_backlog > 0 else b""
        for _ in range(64):  # more came meanwhile: it is newer, read on (bounded: a live stream)
            waiting = reader.waiting()
            if waiting <= 0:
                break
            chunk = reader.read(max(waiting, READ_CHUNK))
            total += len(chunk)
            tail = (tail + chunk)[-self.keep_backlog:] if self.keep_backlog > 0 else b""
        skipped = total - len(tail)
        self.stats.bytes_skipped += skipped
        self.stats.skips += 1
        if self._on_skip is not None:
            self._safe(self._on_skip, skipped)
        return tail

    def _safe(self, fn: Callable, *args):
        try:
            return fn(*args)
        except Exception:  # a consumer bug must not kill the link thread
            _log.exception("link callback failed")
            return None


def wait_for(predicate: Callable[[], bool], timeout: float, poll: float = 0.005) -> bool:
    """Poll ``predicate`` until it is true or ``timeout`` s pass; returns its last value."""
    deadline = time.monotonic() + timeout
    while True:
        if predicate():
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(poll)
