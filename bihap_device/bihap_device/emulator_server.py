"""Serve a :class:`~bihap_device.emulator.DeviceEmulator` over a pty or TCP (rclpy-free).

* :class:`PtyTransport`: ``os.openpty()``; the slave side is put in raw mode (no echo,
  no line discipline) and kept open by the emulator, so a bridge may close and reopen
  it at will. Optionally a symlink (like socat's ``link=``) points at the slave so a
  bridge configured with that path finds a restarted emulator's new pty.
* :class:`TcpTransport`: listens on HOST:PORT (0 = any free port), one client at a time
  (a new client replaces the old), TCP_NODELAY.
* :class:`EmulatorServer`: a thread that pumps bytes both ways and advances the
  emulator either with the wall clock (``realtime``) or to a time set from outside
  (``lockstep``, e.g. from ``/clock``).

Writes never block the device: what the reader does not take is dropped and counted,
as a UART would.
"""

from __future__ import annotations

import errno
import os
import socket
import threading
import time
import tty
from dataclasses import dataclass
from typing import Protocol

from .emulator import DeviceEmulator


@dataclass
class TransportStats:
    """bytes_in/bytes_out: bytes moved. bytes_dropped: output nobody took. clients: connections seen."""

    bytes_in: int = 0
    bytes_out: int = 0
    bytes_dropped: int = 0
    clients: int = 0


class Transport(Protocol):
    """Non-blocking byte transport of the emulator."""

    stats: TransportStats

    def read(self) -> bytes: ...

    def write(self, data: bytes) -> None: ...

    def close(self) -> None: ...

    def describe(self) -> str: ...


class PtyTransport:
    """Pseudo-terminal device; ``path`` is the slave (what the bridge opens).

    Args:
        link: optional symlink path made to point at the slave (replaced atomically;
            removed on close when it still points here).
    """

    def __init__(self, link: str = "") -> None:
        self.stats = TransportStats()
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        self.link = link
        if link:
            tmp = f"{link}.{os.getpid()}.tmp"
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
            os.symlink(self.path, tmp)
            os.replace(tmp, link)

    def read(self) -> bytes:
        try:
            data = os.read(self._master, 65536)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError as exc:  # EIO when no slave is open (we keep one, so rare)
            if exc.errno == errno.EIO:
                return b""
            raise
        self.stats.bytes_in += len(data)
        return data

    def write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            try:
                n = os.write(self._master, view)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                if exc.errno in (errno.EIO, errno.EAGAIN):
                    break
                raise
            self.stats.bytes_out += n
            view = view[n:]
        self.stats.bytes_dropped += len(view)

    def close(self) -> None:
        if self.link:
            try:
                if os.readlink(self.link) == self.path:
                    os.unlink(self.link)
            except OSError:
                pass
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def describe(self) -> str:
        return f"PTY {self.path}"


class TcpTransport:
    """TCP server for one client at a time (the device's Wi-Fi socket)."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        self.stats = TransportStats()
        self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._server.bind((host, port))
        self._server.listen(1)
        self._server.setblocking(False)
        self.host, self.port = self._server.getsockname()[:2]
        self._client: socket.socket | None = None

    @property
    def client_connected(self) -> bool:
        """True while a bridge is connected."""
        return self._client is not None

    def _accept(self) -> None:
        try:
            client, _ = self._server.accept()
        except (BlockingIOError, InterruptedError):
            return
        client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        client.setblocking(False)
        self._drop_client()
        self._client = client
        self.stats.clients += 1

    def _drop_client(self) -> None:
        if self._client is not None:
            try:
                self._client.close()
            except OSError:
                pass
            self._client = None

    def read(self) -> bytes:
        self._accept()
        if self._client is None:
            return b""
        try:
            data = self._client.recv(65536)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            self._drop_client()
            return b""
        if not data:
            self._drop_client()
            return b""
        self.stats.bytes_in += len(data)
        return data

    def write(self, data: bytes) -> None:
        if self._client is None:
            self.stats.bytes_dropped += len(data)
            return
        try:
            n = self._client.send(data)
        except (BlockingIOError, InterruptedError):
            n = 0
        except OSError:
            self._drop_client()
            n = 0
        self.stats.bytes_out += n
        self.stats.bytes_dropped += len(data) - n

    def close(self) -> None:
        self._drop_client()
        self._server.close()

    def describe(self) -> str:
        return f"TCP {self.host}:{self.port}"


class EmulatorServer:
    """Pump bytes between a transport and an emulator, advancing it in time.

    Args:
        emulator: the device.
        transport: where the host is.
        lockstep: advance only to :meth:`set_time` (device s) instead of the wall clock.
        period: pump period, s.
    """

    def __init__(self, emulator: DeviceEmulator, transport: Transport, *, lockstep: bool = False,
                 period: float = 0.001) -> None:
        self.emulator = emulator
        self.transport = transport
        self.lockstep = lockstep
        self.period = period
        self._target_time = 0.0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self.error: BaseException | None = None
        self.t0 = time.monotonic() - emulator.time
        """Real time: ``time.monotonic()`` at device time 0 (device time = monotonic - t0)."""

    def set_time(self, t: float) -> None:
        """Lockstep: let the device run up to time ``t`` (s); earlier times are ignored."""
        self._target_time = max(self._target_time, t)

    def call(self, fn, *args):
        """Run ``fn(emulator, *args)`` under the pump's lock (e.g. operator input)."""
        with self._lock:
            return fn(self.emulator, *args)

    def start(self) -> None:
        """Start the pump thread."""
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="bihap-emulator", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the pump thread (the transport stays open; close it yourself)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)

    def running(self) -> bool:
        """True while the pump thread is alive."""
        return self._thread is not None and self._thread.is_alive()

    def device_to_monotonic(self, t: float) -> float:
        """Real time (``time.monotonic()``) of device time ``t`` (real-time mode)."""
        return self.t0 + t

    def _run(self) -> None:
        self.t0 = t0 = time.monotonic() - self.emulator.time
        try:
            while not self._stop.is_set():
                with self._lock:
                    data = self.transport.read()
                    if data:
                        if not self.lockstep:
                            # bytes that waited out a pump stall act from now, never from the
                            # stale device time before the stall (that would render commands
                            # before they were sent: a negative-latency artefact)
                            self.emulator.advance_to(time.monotonic() - t0)
                        self.emulator.receive(data)
                    target = self._target_time if self.lockstep else time.monotonic() - t0
                    self.emulator.advance_to(target)
                    out = self.emulator.read()
                if out:
                    self.transport.write(out)
                if not data:
                    self._stop.wait(self.period)
        except BaseException as exc:  # reported by the caller; the device "crashed"
            self.error = exc
            raise
