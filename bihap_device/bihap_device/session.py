"""Who may command the device: identity, keys, the handshake and session MACs (rclpy-free).

The handshake (protocol v2, bytes in ``bihap_device/PROTOCOL.md``)::

    device -> host  Announce(device_id, auth)          to a peer without a session, every 0.1 s
    host -> device  Hello(host_nonce, wanted id)       only after the host heard a valid device frame
    device -> host  HelloAck(host_nonce, device_id, auth, challenge, device proof)
    host -> device  Auth(challenge, host proof)        keyed devices only
    device -> host  AuthResult(ok, reason)             keyed devices only

* ``auth = AUTH_NONE`` (serial links, no key): the session exists once the HelloAck is sent
  / received. Anyone who can open the port can do this: the port's file permissions are
  the only protection.
* ``auth = AUTH_HMAC_SHA256`` (a shared key of >= 16 bytes on both ends): the device proves
  the key over the host's fresh nonce (``device_proof``), the host over the device's fresh
  challenge (``host_proof``); both derive ``session_key`` from both nonces. Every command
  frame of the session then carries a counter and an 8-byte HMAC-SHA256 MAC under the
  session key (:func:`bihap_device.protocol.encode` with ``mac_key``); the device drops a
  frame with a bad MAC or a counter not above the last one (replay), and a frame of an
  old session cannot verify under a new key.

Everything is HMAC-SHA256 from the standard library (:mod:`hmac`, :mod:`hashlib`); the
inputs are fixed-length fields behind a distinct label per use, so no proof or key can be
replayed as another.

:class:`HostHandshake` is the host's side (used by the bridge), :class:`DeviceSessions` the
device's (used by the emulator's transports; the ESP32 firmware implements the same).
"""

from __future__ import annotations

import hmac
import os
import secrets
import stat
from dataclasses import dataclass, field
from typing import Callable

from . import protocol as p

KEY_MIN_LEN = 16
"""Shortest accepted key, bytes (a 32-byte random key is what the README provisions)."""

LABEL_DEVICE = b"bihap/2 device"
LABEL_HOST = b"bihap/2 host"
LABEL_SESSION = b"bihap/2 session"


class KeyFileError(ValueError):
    """The key file is missing, unreadable, too permissive or too short (the message says which)."""


def load_key(path: str) -> bytes:
    """The shared key in ``path``: 32+ hex digits (whitespace ignored) or >= 16 raw bytes.

    The file must be a regular file owned by this user and not accessible by group or
    others (``chmod 600``), like an ssh private key.

    Raises:
        KeyFileError: with a one-line reason.
    """
    try:
        st = os.stat(path)
    except OSError as exc:
        raise KeyFileError(f"key_file {path!r}: {exc.strerror}") from None
    if not stat.S_ISREG(st.st_mode):
        raise KeyFileError(f"key_file {path!r} is not a regular file")
    if st.st_mode & 0o077:
        raise KeyFileError(f"key_file {path!r} is accessible by group/others (mode {stat.S_IMODE(st.st_mode):04o}); "
                           f"run: chmod 600 {path}")
    if st.st_uid != os.geteuid():
        raise KeyFileError(f"key_file {path!r} is owned by uid {st.st_uid}, not by this user ({os.geteuid()})")
    try:
        with open(path, "rb") as f:
            data = f.read(4096)
    except OSError as exc:
        raise KeyFileError(f"key_file {path!r}: {exc.strerror}") from None
    text = b"".join(data.split())
    try:
        key = bytes.fromhex(text.decode("ascii")) if text else b""
    except (UnicodeDecodeError, ValueError):
        key = data  # not hex: the raw bytes are the key
    if len(key) < KEY_MIN_LEN:
        raise KeyFileError(f"key_file {path!r} holds {len(key)} key bytes, needs >= {KEY_MIN_LEN} "
                           "(make one with: python -c \"import secrets; print(secrets.token_hex(32))\")")
    return key


def _mac(key: bytes, label: bytes, *parts: bytes) -> bytes:
    return hmac.digest(key, label + b"".join(parts), "sha256")


def device_proof(key: bytes, host_nonce: bytes, challenge: bytes, device_id: bytes) -> bytes:
    """The device's proof of the key in a HelloAck (16 bytes)."""
    return _mac(key, LABEL_DEVICE, host_nonce, challenge, device_id)[:p.PROOF_LEN]


def host_proof(key: bytes, challenge: bytes, host_nonce: bytes, device_id: bytes) -> bytes:
    """The host's proof of the key in an Auth (16 bytes)."""
    return _mac(key, LABEL_HOST, challenge, host_nonce, device_id)[:p.PROOF_LEN]


def session_key(key: bytes, host_nonce: bytes, challenge: bytes, device_id: bytes) -> bytes:
    """The key of one session's frame MACs (32 bytes), fresh for every handshake."""
    return _mac(key, LABEL_SESSION, host_nonce, challenge, device_id)


@dataclass
class Session:
    """One established session, seen from one end.

    device_id: the device's id. key: the session key (None: an unauthenticated session).
    tx_counter: last counter this end used. rx_counter: last counter this end accepted.
    """

    device_id: str
    key: bytes | None = None
    tx_counter: int = 0
    rx_counter: int = 0

    @property
    def authenticated(self) -> bool:
        """True for a keyed (HMAC-SHA256) session."""
        return self.key is not None

    def seal(self, msg: p.Message) -> bytes:
        """Encode ``msg`` for this session (with counter and MAC when keyed)."""
        if self.key is None:
            return p.encode(msg)
        self.tx_counter += 1
        return p.encode(msg, mac_key=self.key, counter=self.tx_counter)

    def check(self, msg: p.Message) -> str | None:
        """Receiver side: None when ``msg`` may act (and its counter is consumed), else why not."""
        if self.key is None:
            return None
        tag = msg.tag
        if tag is None:
            return "no MAC"
        if not hmac.compare_digest(p.frame_mac(self.key, tag.signed), tag.mac):
            return "bad MAC"
        if tag.counter <= self.rx_counter:
            return "replayed counter"
        self.rx_counter = tag.counter
        return None


@dataclass
class Step:
    """What the host does after a handshake frame: ``send`` it, the ``session`` is up, or ``error``."""

    send: p.Message | None = None
    session: Session | None = None
    error: str = ""


class HostHandshake:
    """The host's side of one handshake attempt.

    Args:
        device_id: the device the host wants ('' = any Bi-Hap device).
        key: the shared key (None: talk only to devices that need none).
        token: source of random bytes (tests may pass a deterministic one).
    """

    def __init__(self, device_id: str = "", key: bytes | None = None,
                 token: Callable[[int], bytes] = secrets.token_bytes) -> None:
        self.device_id = device_id
        self._wanted = p.encode_device_id(device_id)
        self.key = key
        self._token = token
        self.host_nonce = b""
        self._ack: p.HelloAck | None = None

    def hello(self) -> p.Hello:
        """The Hello that starts an attempt (a fresh nonce each call)."""
        self.host_nonce = self._token(p.NONCE_LEN)
        self._ack = None
        return p.Hello(host_nonce=self.host_nonce, device_id=self._wanted)

    def on_message(self, msg: p.Message) -> Step | None:
        """Feed a device frame; None when it is not part of this handshake."""
        if isinstance(msg, p.HelloAck) and self.host_nonce and msg.host_nonce == self.host_nonce:
            return self._on_ack(msg)
        if isinstance(msg, p.AuthResult) and self.host_nonce:
            if msg.ok and self._ack is not None:
                ack = self._ack
                return Step(session=Session(p.decode_device_id(ack.device_id),
                                            session_key(self.key, self.host_nonce, ack.challenge, ack.device_id)))
            if not msg.ok:
                return Step(error=f"device refused the handshake: {p.AUTH_REASONS.get(msg.reason, msg.reason)}")
        return None

    def _on_ack(self, ack: p.HelloAck) -> Step:
        device_id = p.decode_device_id(ack.device_id)
        if self.device_id and device_id != self.device_id:
            return Step(error=f"wrong device: {device_id!r} answered, device_id is {self.device_id!r}")
        if ack.protocol != p.PROTOCOL_VERSION:
            return Step(error=f"device speaks protocol {ack.protocol}, this host {p.PROTOCOL_VERSION}")
        if ack.auth == p.AUTH_NONE:
            if self.key is not None:
                return Step(error=f"device {device_id!r} does not authenticate, but key_file is set "
                                  "(refusing an unauthenticated link)")
            return Step(session=Session(device_id))
        if self.key is None:
            return Step(error=f"device {device_id!r} requires a key: set key_file")
        want = device_proof(self.key, self.host_nonce, ack.challenge, ack.device_id)
        if not hmac.compare_digest(want, ack.proof):
            return Step(error=f"device {device_id!r} failed to prove the key (wrong key, or not your device)")
        self._ack = ack
        return Step(send=p.Auth(challenge=ack.challenge,
                                proof=host_proof(self.key, ack.challenge, self.host_nonce, ack.device_id)))


# ---------------------------------------------------------------------- device side


@dataclass
class DeviceLinkStats:
    """Counters of :class:`DeviceSessions` (since boot).

    sessions: sessions established. takeovers: sessions that replaced a live one (keyed:
    a host that proved the key). auth_failures: handshakes refused (bad proof, wrong id,
    busy, stale challenge). rx_unauthenticated: command frames dropped (sender without a
    session, no/bad MAC, replayed counter); ``bad_mac`` and ``replays`` count two of those
    causes. rx_corrupt: frames the session peer's decoder dropped. session_timeouts:
    sessions ended by host silence. hangups: peers disconnected by the device.
    """

    sessions: int = 0
    takeovers: int = 0
    auth_failures: int = 0
    rx_unauthenticated: int = 0
    bad_mac: int = 0
    replays: int = 0
    rx_corrupt: int = 0
    session_timeouts: int = 0
    hangups: int = 0


@dataclass
class _Peer:
    decoder: p.StreamDecoder
    opened: float
    next_announce: float
    pending: tuple[bytes, bytes, float] | None = None  # (host_nonce, challenge, expires)
    out: list[p.Message] = field(default_factory=list)


class DeviceSessions:
    """The device's side of the link: peers, handshakes and the one session that may command.

    Transports report peers (:meth:`open` / :meth:`close`) and their bytes
    (:meth:`receive`); verified command frames of the session go to ``deliver``. A peer
    without a session gets only Announce / HelloAck / AuthResult; a second peer can neither
    end a live session nor command the device, except a keyed host that proves the key
    (it takes the session over: it *is* the host). A session ends when its peer closes,
    when it is silent for ``session_timeout`` s (then ``on_session_end`` runs: the device
    zeroes its torque), or when taken over.

    Args:
        device_id: this device's id. key: the shared key, None for an unauthenticated device.
        deliver: called with each verified command (TorqueCommand, Config, Ping, Recentre).
        stamp: stamps an outgoing device message (the device's sequence and clock).
        on_refused: called when a peer is refused (the firmware latches AUTH_REFUSED).
        on_session_end: called when the session ends without a successor.
        session_timeout / announce_period / handshake_timeout: s, on the ``now`` clock
            (wall clock: the link runs in real time even when the device is in lockstep).
        hangup_idle: disconnect a peer that has no session ``handshake_timeout`` s after it
            connected (TCP; False for a transport with one fixed peer, like a pty).
        token: source of random bytes.
    """

    def __init__(self, device_id: str, key: bytes | None, *, deliver: Callable[[p.Message], None],
                 stamp: Callable[[p.Message], p.Message] = lambda m: m,
                 on_refused: Callable[[], None] = lambda: None,
                 on_session_end: Callable[[], None] = lambda: None,
                 session_timeout: float = 1.0, announce_period: float = 0.1, handshake_timeout: float = 2.0,
                 hangup_idle: bool = True, token: Callable[[int], bytes] = secrets.token_bytes) -> None:
        if key is not None and len(key) < KEY_MIN_LEN:
            raise ValueError(f"key must be >= {KEY_MIN_LEN} bytes")
        self.device_id = device_id
        self._id = p.encode_device_id(device_id)
        self.key = key
        self.auth = p.AUTH_NONE if key is None else p.AUTH_HMAC_SHA256
        self._deliver, self._stamp = deliver, stamp
        self._on_refused, self._on_session_end = on_refused, on_session_end
        self.session_timeout = session_timeout
        self.announce_period = announce_period
        self.handshake_timeout = handshake_timeout
        self.hangup_idle = hangup_idle
        self._token = token
        self.stats = DeviceLinkStats()
        self.peers: dict[int, _Peer] = {}
        self.active: int | None = None
        self.session: Session | None = None
        self._last_valid = 0.0
        self._hangups: list[int] = []

    # ------------------------------------------------------------------ transport side

    def open(self, peer: int, now: float) -> None:
        """A peer connected (TCP accept; the pty at start): it is announced to at once."""
        self.peers[peer] = _Peer(p.StreamDecoder(accept=p.HOST_TO_DEVICE), now, now)
        self._announce_due(peer, now)

    def close(self, peer: int) -> None:
        """A peer went away (EOF, error, hang-up); its session ends."""
        self.peers.pop(peer, None)
        if peer == self.active:
            self._end_session()

    def receive(self, peer: int, data: bytes, now: float) -> None:
        """Bytes from ``peer``."""
        st = self.peers.get(peer)
        if st is None:
            return
        before = st.decoder.stats.dropped
        for msg in st.decoder.feed(data):
            self._handle(peer, st, msg, now)
        if peer == self.active:
            self.stats.rx_corrupt += st.decoder.stats.dropped - before

    def poll(self, now: float) -> None:
        """Timers: session silence, stale handshakes, announces."""
        if self.active is not None and now - self._last_valid > self.session_timeout:
            self.stats.session_timeouts += 1
            self._end_session()
        for peer, st in list(self.peers.items()):
            if peer == self.active:
                continue
            if st.pending is not None and now > st.pending[2]:
                st.pending = None
            if self.hangup_idle and now - st.opened > self.handshake_timeout:
                self._hangup(peer)
                continue
            self._announce_due(peer, now)

    def take_output(self, peer: int) -> list[p.Message]:
        """Stamped messages for ``peer`` (drains them)."""
        st = self.peers.get(peer)
        if st is None or not st.out:
            return []
        out, st.out = st.out, []
        return out

    def take_hangups(self) -> list[int]:
        """Peers the device wants disconnected (drains the list)."""
        out, self._hangups = self._hangups, []
        return out

    # ------------------------------------------------------------------ protocol

    def _send(self, st: _Peer, msg: p.Message) -> None:
        st.out.append(self._stamp(msg))

    def _announce_due(self, peer: int, now: float) -> None:
        st = self.peers[peer]
        if peer != self.active and now >= st.next_announce:
            self._send(st, p.Announce(device_id=self._id, auth=self.auth))
            st.next_announce = now + self.announce_period

    def _refuse(self, peer: int, st: _Peer, reason: int) -> None:
        self.stats.auth_failures += 1
        self._send(st, p.AuthResult(ok=0, reason=reason))
        self._on_refused()
        if peer != self.active:
            self._hangup(peer)

    def _hangup(self, peer: int) -> None:
        if peer not in self._hangups:
            self._hangups.append(peer)
            self.stats.hangups += 1

    def _start_session(self, peer: int, session: Session, now: float) -> None:
        if self.active is not None and self.active != peer:
            self.stats.takeovers += 1
            self._hangup(self.active)
        self.active, self.session, self._last_valid = peer, session, now
        self.stats.sessions += 1
        self.peers[peer].decoder.reset_sequence()

    def _end_session(self) -> None:
        self.active, self.session = None, None
        self._on_session_end()

    def _handle(self, peer: int, st: _Peer, msg: p.Message, now: float) -> None:
        if isinstance(msg, p.Hello):
            self._on_hello(peer, st, msg, now)
        elif isinstance(msg, p.Auth):
            self._on_auth(peer, st, msg, now)
        elif peer == self.active and self.session is not None:
            why = self.session.check(msg)
            if why is None:
                self._last_valid = now
                self._deliver(msg)
                return
            self.stats.rx_unauthenticated += 1
            if why == "bad MAC":
                self.stats.bad_mac += 1
            elif why == "replayed counter":
                self.stats.replays += 1
            self._on_refused()
        else:
            self.stats.rx_unauthenticated += 1
            self._on_refused()

    def _on_hello(self, peer: int, st: _Peer, msg: p.Hello, now: float) -> None:
        if any(msg.device_id) and msg.device_id != self._id:
            self._refuse(peer, st, 4)
            return
        if self.key is None:
            if self.active is not None and self.active != peer and now - self._last_valid <= self.session_timeout:
                self._refuse(peer, st, 3)  # first come, first served: no eviction of a live host
                return
            self._send(st, p.HelloAck(host_nonce=msg.host_nonce, device_id=self._id, auth=p.AUTH_NONE))
            self._start_session(peer, Session(self.device_id), now)
            return
        challenge = self._token(p.NONCE_LEN)
        st.pending = (msg.host_nonce, challenge, now + self.handshake_timeout)
        self._send(st, p.HelloAck(host_nonce=msg.host_nonce, device_id=self._id, auth=p.AUTH_HMAC_SHA256,
                                  challenge=challenge,
                                  proof=device_proof(self.key, msg.host_nonce, challenge, self._id)))

    def _on_auth(self, peer: int, st: _Peer, msg: p.Auth, now: float) -> None:
        if self.key is None:
            return  # nothing to prove to an unauthenticated device
        pending, st.pending = st.pending, None  # a challenge is good for one answer only
        if pending is None or now > pending[2] or not hmac.compare_digest(pending[1], msg.challenge):
            self._refuse(peer, st, 2)
            return
        host_nonce, challenge, _ = pending
        if not hmac.compare_digest(host_proof(self.key, challenge, host_nonce, self._id), msg.proof):
            self._refuse(peer, st, 1)
            return
        self._send(st, p.AuthResult(ok=1, reason=0))
        self._start_session(peer, Session(self.device_id, session_key(self.key, host_nonce, challenge, self._id)),
                            now)
