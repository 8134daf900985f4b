"""Serve a :class:`~bihap_device.emulator.DeviceEmulator` over a pty or TCP (rclpy-free).

* :class:`PtyTransport`: ``os.openpty()``; the slave side is put in raw mode (no echo,
  no line discipline) and kept open by the emulator, so a bridge may close and reopen
  it at will. Optionally a symlink (like socat's ``link=``) points at the slave so a
  bridge configured with that path finds a restarted emulator's new pty; the link is
  replaced at start (a stale one from a killed emulator included) and removed on close.
  A pty has one peer (the process that opened the slave).
* :class:`TcpTransport`: listens on HOST:PORT (0 = any free port), TCP_NODELAY, up to
  ``max_clients`` peers at once. A new client never evicts the present one: every peer
  goes through the device's handshake, and only the session's host may command.
* :class:`EmulatorServer`: a thread that pumps bytes both ways through
  :class:`~bihap_device.session.DeviceSessions` (handshake, authentication, the one
  session that may command) and advances the emulator either with the wall clock
  (``realtime``) or to a time set from outside (``lockstep``, e.g. from ``/clock``).
  Device telemetry goes to the session's host only. In lockstep the pump sleeps until host
  bytes arrive, the time is set or :data:`LOCKSTEP_IDLE_WAIT` passes (a device whose time stands
  still has nothing to do each millisecond: in the game graph the 1 kHz idle pump was most of the
  emulator's CPU between steps); in real time it runs every ``period``.

Writes never block the device: what the reader does not take is dropped and counted,
as a UART would.
"""

from __future__ import annotations

import errno
import fcntl
import os
import select
import socket
import threading
import time
import tty
from collections import deque
from dataclasses import dataclass
from typing import Protocol

from . import protocol as p
from .emulator import DeviceEmulator
from .link_model import LinkDelay
from .session import DeviceSessions

#: Longest lockstep pump sleep without host bytes or a new time, s (wall): the sessions' wall-clock
#: timers (announces every 0.1 s, host silence 1 s, stale handshakes) keep their timing to 20 ms
LOCKSTEP_IDLE_WAIT = 0.02

Polled = tuple[list[int], list[int], list[tuple[int, bytes]]]
"""(peers opened, peers closed, (peer, bytes) received) since the last poll."""


@dataclass
class TransportStats:
    """bytes_in/bytes_out: bytes moved. bytes_dropped: output nobody took. clients: connections
    seen. refused: connections closed at once because ``max_clients`` peers were connected."""

    bytes_in: int = 0
    bytes_out: int = 0
    bytes_dropped: int = 0
    clients: int = 0
    refused: int = 0


class Transport(Protocol):
    """Non-blocking byte transport of the emulator, with numbered peers."""

    stats: TransportStats
    single_peer: bool

    @property
    def peers(self) -> "list[int] | tuple[int, ...]": ...

    def poll(self) -> Polled: ...

    def fds(self) -> list[int]:
        """File descriptors whose readability means :meth:`poll` has news."""
        ...

    def send(self, peer: int, data: bytes) -> None: ...

    def hangup(self, peer: int) -> None: ...

    def close(self) -> None: ...

    def describe(self) -> str: ...


class PtyTransport:
    """Pseudo-terminal device; ``path`` is the slave (what the bridge opens); one peer, 0.

    Args:
        link: optional symlink path made to point at the slave (replaced atomically, so a
            stale link left by a killed emulator is replaced too; removed on close when it
            still points here). While the emulator lives it holds an exclusive ``flock`` on
            ``<link>.lock`` (the kernel drops it when the process dies, SIGKILL included): a
            bridge opens a link only while somebody holds that lock, so a dead emulator's
            link never leads it to whatever process gets the freed pty number next.

    Raises:
        OSError: another running emulator holds ``link``.
    """

    single_peer = True

    def __init__(self, link: str = "") -> None:
        self.stats = TransportStats()
        self.link = link
        self._lock_fd: int | None = None
        if link:
            fd = os.open(f"{link}.lock", os.O_RDWR | os.O_CREAT, 0o600)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                raise OSError(f"pty link {link} is held by a running emulator ({link}.lock is locked)") from None
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            self._lock_fd = fd
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        self._closed = False
        if link:
            tmp = f"{link}.{os.getpid()}.tmp"
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
            os.symlink(self.path, tmp)
            os.replace(tmp, link)

    peers = (0,)
    """The one peer (whoever has the slave open); there from the start, never closes."""

    def poll(self) -> Polled:
        data = self.read()
        return [], [], [(0, data)] if data else []

    def fds(self) -> list[int]:
        return [] if self._closed else [self._master]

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

    def send(self, peer: int, data: bytes) -> None:
        self.write(data)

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

    def hangup(self, peer: int) -> None:
        """A pty cannot hang up on its one peer."""

    def remove_link(self) -> None:
        """Remove the symlink if it still points at this pty (idempotent)."""
        if self.link:
            try:
                if os.readlink(self.link) == self.path:
                    os.unlink(self.link)
            except OSError:
                pass

    def close(self) -> None:
        self.remove_link()
        if self._closed:
            return
        self._closed = True
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
        if self._lock_fd is not None:
            try:
                os.unlink(f"{self.link}.lock")
            except OSError:
                pass
            os.close(self._lock_fd)  # releases the lock
            self._lock_fd = None

    def describe(self) -> str:
        return f"PTY {self.path}"


class TcpTransport:
    """TCP server of the device's Wi-Fi socket: up to ``max_clients`` peers at once (numbered
    from 1); one more is accepted and closed at once (counted in ``stats.refused``)."""

    single_peer = False

    def __init__(self, host: str = "127.0.0.1", port: int = 0, max_clients: int = 4) -> None:
        self.stats = TransportStats()
        self.max_clients = max_clients
        self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._server.bind((host, port))
        self._server.listen(8)
        self._server.setblocking(False)
        self.host, self.port = self._server.getsockname()[:2]
        self._clients: dict[int, socket.socket] = {}
        self._next_id = 1

    @property
    def client_connected(self) -> bool:
        """True while at least one peer is connected."""
        return bool(self._clients)

    @property
    def peers(self) -> list[int]:
        """Connected peers."""
        return list(self._clients)

    def poll(self) -> Polled:
        opened: list[int] = []
        closed: list[int] = []
        chunks: list[tuple[int, bytes]] = []
        while True:
            try:
                client, _ = self._server.accept()
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            if len(self._clients) >= self.max_clients:
                self.stats.refused += 1
                client.close()
                continue
            client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            client.setblocking(False)
            peer, self._next_id = self._next_id, self._next_id + 1
            self._clients[peer] = client
            self.stats.clients += 1
            opened.append(peer)
        for peer, client in list(self._clients.items()):
            try:
                data = client.recv(65536)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:
                data = b""
            if not data:  # EOF or error: the peer is gone
                self._drop(peer)
                closed.append(peer)
                continue
            self.stats.bytes_in += len(data)
            chunks.append((peer, data))
        return opened, closed, chunks

    def fds(self) -> list[int]:
        return [self._server.fileno(), *(c.fileno() for c in self._clients.values())]

    def send(self, peer: int, data: bytes) -> None:
        client = self._clients.get(peer)
        if client is None:
            self.stats.bytes_dropped += len(data)
            return
        try:
            n = client.send(data)
        except (BlockingIOError, InterruptedError):
            n = 0
        except OSError:
            self._drop(peer)
            n = 0
        self.stats.bytes_out += n
        self.stats.bytes_dropped += len(data) - n

    def hangup(self, peer: int) -> None:
        """Disconnect ``peer`` (not reported by a later poll)."""
        self._drop(peer)

    def _drop(self, peer: int) -> None:
        client = self._clients.pop(peer, None)
        if client is not None:
            try:
                client.close()
            except OSError:
                pass

    def close(self) -> None:
        for peer in list(self._clients):
            self._drop(peer)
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
        device_id: the device's id (answered in the handshake).
        key: shared key; None = an unauthenticated device (any host that opens the port may
            command it; say so where it matters).
        session_timeout: host silence that ends its session, s (wall clock).
        link: delay model of the host -> device direction (:mod:`bihap_device.link_model`);
            None = a wire (bytes act when read).
    """

    def __init__(self, emulator: DeviceEmulator, transport: Transport, *, lockstep: bool = False,
                 period: float = 0.001, device_id: str = "bihap-emulator", key: bytes | None = None,
                 session_timeout: float = 1.0, link: LinkDelay | None = None) -> None:
        self.emulator = emulator
        self.link = link if link is not None and link.enabled else None
        self._in_flight: deque[tuple[float, int, bytes]] = deque()  # (device arrival time, peer, bytes)
        self.transport = transport
        self.lockstep = lockstep
        self.period = period
        self.sessions = DeviceSessions(
            device_id, key, deliver=emulator.handle, stamp=emulator.stamp,
            on_refused=emulator.firmware.refused, on_session_end=emulator.end_session,
            session_timeout=session_timeout, hangup_idle=not getattr(transport, "single_peer", False))
        emulator.link = self.sessions
        self.frames_unsent = 0
        """Device frames produced while no host held a session (not sent anywhere)."""
        self.wakes = 0
        """Pump iterations so far (each a poll of the transport)."""
        self._target_time = 0.0
        self._stop = threading.Event()
        self._wake = threading.Event()  # set_time / stop: the pump runs now, not after its period
        self._wake_r = self._wake_w = -1  # the same for the lockstep pump's poll (a pipe while it runs)
        self._pipe_lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._poller: select.poll | None = None
        self._poll_fds: list[int] = []
        self._lock = threading.Lock()
        self.error: BaseException | None = None
        self.t0 = time.monotonic() - emulator.time
        """Real time: ``time.monotonic()`` at device time 0 (device time = monotonic - t0)."""

    def set_time(self, t: float) -> None:
        """Lockstep: let the device run up to time ``t`` (s); earlier times are ignored. The
        pump wakes at once (a lockstep step waits on the device's frames up to ``t``)."""
        self._target_time = max(self._target_time, t)
        self._wake.set()
        self._nudge()

    def _nudge(self) -> None:
        """Wake the lockstep pump's poll."""
        with self._pipe_lock:  # never a write to a closed (and maybe reused) descriptor
            if self._wake_w >= 0:
                try:
                    os.write(self._wake_w, b"!")
                except BlockingIOError:
                    pass  # full: it is awake anyway

    def call(self, fn, *args):
        """Run ``fn(emulator, *args)`` under the pump's lock (e.g. operator input)."""
        with self._lock:
            return fn(self.emulator, *args)

    def start(self) -> None:
        """Start the pump thread."""
        self._stop.clear()
        self._wake.clear()
        with self._pipe_lock:
            if self._wake_r < 0:
                self._wake_r, self._wake_w = os.pipe()
                os.set_blocking(self._wake_r, False)
                os.set_blocking(self._wake_w, False)
                self._poll_fds = []  # a new pipe: register again
        self._thread = threading.Thread(target=self._run, name="bihap-emulator", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the pump thread (the transport stays open; close it yourself)."""
        self._stop.set()
        self._wake.set()
        self._nudge()
        if self._thread is not None:
            self._thread.join(2.0)
        if not self.running():
            with self._pipe_lock:
                for fd in (self._wake_r, self._wake_w):
                    if fd >= 0:
                        os.close(fd)
                self._wake_r = self._wake_w = -1

    def running(self) -> bool:
        """True while the pump thread is alive."""
        return self._thread is not None and self._thread.is_alive()

    def device_to_monotonic(self, t: float) -> float:
        """Real time (``time.monotonic()``) of device time ``t`` (real-time mode)."""
        return self.t0 + t

    def _idle_wait(self) -> None:
        """Lockstep: sleep until host bytes, a new time or stop, at most
        :data:`LOCKSTEP_IDLE_WAIT` (a transport without descriptors: one ``period``)."""
        fds = self.transport.fds() if hasattr(self.transport, "fds") else []
        if not fds:
            self._wake.wait(self.period)
            self._wake.clear()
            return
        if self._poll_fds != fds:
            self._poller = select.poll()
            for fd in (self._wake_r, *fds):
                self._poller.register(fd, select.POLLIN)
            self._poll_fds = fds
        if self._wake.is_set():  # set before this wait: run now
            self._wake.clear()
        else:
            self._poller.poll(1000 * LOCKSTEP_IDLE_WAIT)
            self._wake.clear()
        try:
            os.read(self._wake_r, 4096)
        except BlockingIOError:
            pass

    def _run(self) -> None:
        self.t0 = t0 = time.monotonic() - self.emulator.time
        sessions, transport = self.sessions, self.transport
        with self._lock:
            for peer in transport.peers:  # peers already there (the pty's one) are announced to
                sessions.open(peer, time.monotonic())
        try:
            while not self._stop.is_set():
                self.wakes += 1
                opened, closed, chunks = transport.poll()
                now = time.monotonic()
                with self._lock:
                    for peer in opened:
                        sessions.open(peer, now)
                    for peer in closed:
                        sessions.close(peer)
                    before = sessions.active
                    if chunks and not self.lockstep:
                        # bytes that waited out a pump stall act from now, never from the
                        # stale device time before the stall (that would render commands
                        # before they were sent: a negative-latency artefact)
                        self.emulator.advance_to(now - t0)
                    earlier = self.emulator.pop_messages()  # stamped before this data acted
                    if self.link is None:
                        for peer, data in chunks:
                            sessions.receive(peer, data, now)
                    else:  # the link model: each chunk acts at its arrival time (device clock)
                        for peer, data in chunks:
                            self._in_flight.append((self.link.arrival(self.emulator.time), peer, data))
                    sessions.poll(now)
                    target = self._target_time if self.lockstep else time.monotonic() - t0
                    while self._in_flight and self._in_flight[0][0] <= target:
                        due, peer, data = self._in_flight.popleft()
                        self.emulator.advance_to(due)
                        sessions.receive(peer, data, now if self.lockstep else t0 + due)
                    self.emulator.advance_to(target)
                    later = self.emulator.pop_messages()
                    replies = {peer: sessions.take_output(peer) for peer in list(sessions.peers)}
                    active = sessions.active
                    hangups = sessions.take_hangups()
                # each peer gets its frames in the order they were stamped (no false seq gaps)
                for peer, msgs in replies.items():
                    frames = (earlier if peer == active == before else []) + msgs + \
                        (later if peer == active else [])
                    if frames:
                        transport.send(peer, b"".join(p.encode(m) for m in frames))
                if active is None or active != before:
                    self.frames_unsent += len(earlier)
                if active is None:
                    self.frames_unsent += len(later)
                for peer in hangups:
                    transport.hangup(peer)
                    with self._lock:
                        sessions.close(peer)
                if not chunks:
                    if self.lockstep:
                        self._idle_wait()
                    else:
                        # (in-flight chunks are due at most one period late)
                        self._wake.wait(self.period)
                        self._wake.clear()
        except BaseException as exc:  # reported by the caller; the device "crashed"
            self.error = exc
            raise
