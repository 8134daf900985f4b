"""rosbag2 (metadata version 9, MCAP storage) writing and reading, without rclpy.

Writing goes through ``rosbags`` (``Writer(path, version=9,
storage_plugin=StoragePlugin.MCAP)``) with the real interface definitions
(:mod:`bihap_eval.bags.message_types`), the publishers' QoS profiles and the receive
timestamps the caller gives.

Crash safety. rosbags' MCAP writer keeps the current chunk in memory and only
writes it when it exceeds 1 MiB or at close; the summary (indexes, statistics)
and ``metadata.yaml`` are only written at close. :class:`BagWriter` therefore
closes the pending chunk and flushes the file every ``flush_period`` seconds
(default 0.5 s): after SIGKILL everything older than that is in complete chunk
records on disk (in the OS page cache; pass ``fsync=True`` to survive power
loss too). Such a bag has no summary, no footer and no ``metadata.yaml``;
:func:`read_bag` reads it anyway (a linear scan that stops at the torn tail; the
``mcap`` package's ``StreamReader`` reads the same records up to there),
and :func:`reindex` turns it back into a complete bag.

A bag that exists is never overwritten: :class:`BagWriter` raises
:class:`BagExistsError`.

Timestamps are integer nanoseconds (the bag's receive time, ``log_time`` in MCAP).
"""

from __future__ import annotations

import io
import math
import os
import shutil
import struct
import threading
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import lz4.frame
import yaml
import zstandard
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import Reader, StoragePlugin, Writer, WriterError
from rosbags.rosbag2.metadata import parse_qos
from rosbags.rosbag2.storage_mcap import McapWriter

from bihap_eval.bags.message_types import MessageDefinitionError, MessageTypes

__all__ = [
    'BagError',
    'BagExistsError',
    'BagMessage',
    'BagReader',
    'BagWriter',
    'DecodedMessage',
    'INFINITE_NS',
    'TopicSummary',
    'find_mcap',
    'make_qos',
    'read_bag',
    'read_custom_data',
    'read_bag_decoded',
    'reindex',
]

MCAP_MAGIC = b'\x89MCAP0\r\n'
#: rmw's "infinite" duration (RMW_DURATION_INFINITE), what rosbag2 writes for unset deadlines.
INFINITE_NS: int = 2**63 - 1


class BagError(Exception):
    """A bag cannot be written or read."""


class BagExistsError(BagError, FileExistsError):
    """The output path exists already; bags are never overwritten."""


class BagMessage(NamedTuple):
    """One serialized message of a bag.

    Attributes:
        topic: topic name.
        msgtype: ``pkg/msg/Name``.
        timestamp: receive time (ns).
        data: CDR bytes as on the wire (with the 4-byte encapsulation header).
    """

    topic: str
    msgtype: str
    timestamp: int
    data: bytes


class DecodedMessage(NamedTuple):
    """One decoded message: as :class:`BagMessage` with ``msg`` a rosbags dataclass."""

    topic: str
    msgtype: str
    timestamp: int
    msg: Any


@dataclass
class TopicSummary:
    """What a bag holds on one topic.

    Attributes:
        topic: topic name.
        msgtype: message type.
        count: number of messages.
        qos: offered QoS profiles recorded for the topic.
        msgdef: the schema text stored in the bag.
    """

    topic: str
    msgtype: str
    count: int = 0
    qos: list[Qos] = field(default_factory=list)
    msgdef: str = ''


def _qos_time(ns: int) -> QosTime:
    ns = int(ns)
    if ns >= INFINITE_NS or ns < 0:
        ns = INFINITE_NS
    return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)


def make_qos(
    *,
    reliability: str = 'reliable',
    durability: str = 'volatile',
    history: str = 'unknown',
    depth: int = 0,
    deadline_ns: int = INFINITE_NS,
    lifespan_ns: int = INFINITE_NS,
    liveliness: str = 'automatic',
    liveliness_lease_duration_ns: int = INFINITE_NS,
    avoid_ros_namespace_conventions: bool = False,
) -> Qos:
    """A QoS profile as rosbag2 v9 records it (``offered_qos_profiles`` entry).

    Policy names are the rmw ones in lower case (``reliable``, ``best_effort``,
    ``volatile``, ``transient_local``, ``keep_last``, ``unknown`` ...). Durations
    are nanoseconds; ``INFINITE_NS`` (or more) is written as rmw's infinite duration
    (9223372036 s 854775807 ns), as ``ros2 bag record`` does. A publisher's endpoint
    info reports history ``unknown`` and depth 0, which is what rosbag2 stores too.

    Raises:
        ValueError: an unknown policy name.
    """
    try:
        return Qos(
            history=QosHistory[history.upper()],
            depth=int(depth),
            reliability=QosReliability[reliability.upper()],
            durability=QosDurability[durability.upper()],
            deadline=_qos_time(deadline_ns),
            lifespan=_qos_time(lifespan_ns),
            liveliness=QosLiveliness[liveliness.upper()],
            liveliness_lease_duration=_qos_time(liveliness_lease_duration_ns),
            avoid_ros_namespace_conventions=bool(avoid_ros_namespace_conventions),
        )
    except KeyError as err:
        raise ValueError(f'unknown QoS policy value {err}') from None


# ============================================================================ writing


class BagWriter:
    """Writes one rosbag2 v9 MCAP bag; crash-tolerant, never overwrites.

    Use as a context manager or call :meth:`close`. Thread-safe.

    Args:
        path: the bag directory to create (must not exist).
        types: message definitions; default a fresh :class:`MessageTypes`.
        flush_period: at most this long (s) between a write and the chunk holding
            it reaching the file; 0 flushes after every write (slow); ``math.inf``
            leaves it to rosbags (1 MiB chunks) and :meth:`close`.
        fsync: also ``os.fsync`` at each flush (survives power loss, slower).
        custom_data: strings for ``metadata.yaml`` ``custom_data``.
        clock: monotonic clock (s) used for the flush schedule (for tests).

    Raises:
        BagExistsError: ``path`` exists.
        BagError: the bag cannot be created.
    """

    def __init__(
        self,
        path: Path | str,
        *,
        types: MessageTypes | None = None,
        flush_period: float = 0.5,
        fsync: bool = False,
        custom_data: dict[str, str] | None = None,
        clock: Any = time.monotonic,
    ) -> None:
        self.path = Path(path)
        if not flush_period >= 0.0:  # also rejects NaN; inf = only at 1 MiB chunks and close
            raise ValueError(f'flush_period must be >= 0, got {flush_period}')
        if os.path.lexists(self.path):
            raise BagExistsError(f'{self.path} exists already; a bag is never overwritten, choose a new output path')
        self.types = types if types is not None else MessageTypes()
        self.flush_period = float(flush_period)
        self.fsync = bool(fsync)
        self._clock = clock
        self._lock = threading.Lock()
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        for key, value in (custom_data or {}).items():
            self._writer.set_custom_data(str(key), str(value))
        try:
            self._writer.open()
        except WriterError as err:
            if os.path.lexists(self.path):
                raise BagExistsError(f'{self.path} exists already; a bag is never overwritten') from err
            raise BagError(str(err)) from err
        except OSError as err:
            raise BagError(f'cannot create bag {self.path}: {err}') from err
        storage = self._writer.storage
        if not (isinstance(storage, McapWriter) and hasattr(storage, 'close_chunk') and hasattr(storage, 'chunk')):
            self._writer.abort()
            raise BagError('unsupported rosbags version: its MCAP writer lacks close_chunk/chunk (pin rosbags 0.11.x)')
        self._storage: McapWriter = storage
        storage.bio.flush()  # magic + header on disk at once: a valid (empty) MCAP from the start
        self._conns: dict[str, Any] = {}
        self._last_flush = self._clock()
        self._closed = False
        self.message_count = 0
        self.bytes_written = 0
        self.flush_count = 0

    @property
    def mcap_path(self) -> Path:
        """The ``.mcap`` file inside the bag directory."""
        return self._storage.path

    @property
    def topics(self) -> dict[str, str]:
        """Topic -> message type of the topics added so far."""
        return {t: c.msgtype for t, c in self._conns.items()}

    def counts(self) -> dict[str, int]:
        """Messages written per topic so far."""
        with self._lock:
            return {t: self._writer.counts[c.id] for t, c in self._conns.items()}

    def add_topic(
        self,
        topic: str,
        msgtype: str,
        offered_qos: Sequence[Qos] = (),
        *,
        msgdef: str | None = None,
        rihs01: str | None = None,
    ) -> None:
        """Register a topic before writing to it (idempotent for the same type).

        Args:
            topic: topic name.
            msgtype: ``pkg/msg/Name``.
            offered_qos: the publishers' QoS profiles (:func:`make_qos`).
            msgdef, rihs01: schema text and hash to store instead of the ones
                looked up in :attr:`types` (used when copying bags).

        Raises:
            BagError: the topic was added with another type, or the bag is closed.
            MessageDefinitionError: no definition for ``msgtype``.
        """
        with self._lock:
            self._check_open()
            have = self._conns.get(topic)
            if have is not None:
                if have.msgtype != msgtype:
                    raise BagError(f'topic {topic} is recorded as {have.msgtype}, not {msgtype}')
                return
            if msgdef is None or rihs01 is None:
                info = self.types.info(msgtype)
                msgdef = info.msgdef if msgdef is None else msgdef
                rihs01 = info.rihs01 if rihs01 is None else rihs01
            self._conns[topic] = self._writer.add_connection(
                topic, msgtype, msgdef=msgdef, rihs01=rihs01, offered_qos_profiles=list(offered_qos)
            )

    def set_custom_data(self, key: str, value: str) -> None:
        """Set (or replace) one ``metadata.yaml`` ``custom_data`` entry; written at :meth:`close`."""
        with self._lock:
            self._check_open()
            self._writer.set_custom_data(str(key), str(value))

    def write(self, topic: str, timestamp: int, data: bytes | memoryview) -> None:
        """Write one serialized (CDR) message received at ``timestamp`` (ns).

        Raises:
            BagError: unknown topic, bad timestamp, or closed bag.
        """
        with self._lock:
            self._check_open()
            conn = self._conns.get(topic)
            if conn is None:
                raise BagError(f'topic {topic} was not added')
            ts = int(timestamp)
            if not 0 <= ts < 2**63:
                raise BagError(f'timestamp out of range: {timestamp}')
            self._writer.write(conn, ts, data)
            self.message_count += 1
            self.bytes_written += len(data)
            if self._clock() - self._last_flush >= self.flush_period:
                self._flush_locked()

    def flush(self, *, force: bool = True) -> bool:
        """Put the pending chunk on disk now (``force``) or when the flush period is due.

        Returns:
            True when a chunk was written.
        """
        with self._lock:
            if self._closed:
                return False
            if not force and self._clock() - self._last_flush < self.flush_period:
                return False
            return self._flush_locked()

    def _flush_locked(self) -> bool:
        self._last_flush = self._clock()
        if not self._storage.chunk.msgs:  # nothing but schema/channel records pending
            return False
        self._storage.close_chunk()
        self._storage.bio.flush()
        if self.fsync:
            os.fsync(self._storage.bio.fileno())
        self.flush_count += 1
        return True

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f'bag {self.path} is closed')

    def close(self) -> None:
        """Finalise: write the MCAP summary and footer, then ``metadata.yaml``."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            if not self._storage.chunk.msgs:
                # a last chunk of only schema/channel records (a topic added after the last
                # flush that got no message): give it the 0/0 time range MCAP writers use,
                # not rosbags' "no message yet" sentinels (2**63-1 > 0)
                self._storage.chunk.message_start_time = 0
            self._writer.close()

    def abort(self) -> None:
        """Close the file without summary or metadata (as a crash would leave it)."""
        with self._lock:
            if not self._closed:
                self._closed = True
                self._writer.abort()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ============================================================================ reading


def find_mcap(path: Path | str) -> Path:
    """The MCAP file of a bag: ``path`` itself, or the single ``*.mcap`` in the directory.

    Raises:
        BagError: missing, or several files with no ``metadata.yaml`` to choose.
    """
    p = Path(path)
    if p.is_file():
        return p
    if not p.is_dir():
        raise BagError(f'no bag at {p}')
    meta = p / 'metadata.yaml'
    if meta.is_file():
        try:
            info = yaml.safe_load(meta.read_text(encoding='utf-8'))['rosbag2_bagfile_information']
            files = [p / f for f in info.get('relative_file_paths', [])]
            files = [f for f in files if f.is_file()]
            if len(files) == 1:
                return files[0]
        except (yaml.YAMLError, KeyError, TypeError):
            pass
    found = sorted(p.glob('*.mcap'))
    if len(found) == 1:
        return found[0]
    if not found:
        raise BagError(f'no .mcap file in {p}')
    raise BagError(f'several .mcap files in {p} and no metadata.yaml naming one: {[f.name for f in found]}')


def read_custom_data(path: Path | str) -> dict[str, str]:
    """The ``custom_data`` of a bag's ``metadata.yaml`` (empty without one or without entries)."""

    p = Path(path)
    meta = (p if p.is_dir() else p.parent) / 'metadata.yaml'
    try:
        doc = yaml.safe_load(meta.read_text()) or {}
    except (OSError, yaml.YAMLError):
        return {}
    info = doc.get('rosbag2_bagfile_information') or {}
    data = info.get('custom_data') or {}
    return {str(k): str(v) for k, v in data.items()} if isinstance(data, dict) else {}


def _has_footer(mcap: Path) -> bool:
    try:
        size = mcap.stat().st_size
        if size < 2 * len(MCAP_MAGIC) + 37:
            return False
        with mcap.open('rb') as f:
            f.seek(-len(MCAP_MAGIC), io.SEEK_END)
            return f.read() == MCAP_MAGIC
    except OSError:
        return False


def _qos_from_channel_metadata(metadata: dict[str, str]) -> list[Qos]:
    text = metadata.get('offered_qos_profiles', '')
    if not text:
        return []
    try:
        return parse_qos(text)
    except Exception:  # a foreign or malformed profile list is not fatal for reading
        return []


_REC = struct.Struct('<BQ')  # record opcode, length
_MSG = struct.Struct('<HIQQ')  # channel id, sequence, log time, publish time
_U16 = struct.Struct('<H').unpack_from
_U32 = struct.Struct('<I').unpack_from
_U64 = struct.Struct('<Q').unpack_from
_CHUNK = struct.Struct('<QQQI')  # start, end, uncompressed size, crc
_OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_DATA_END = 0x02, 0x03, 0x04, 0x05, 0x06, 0x0F


class _Torn(Exception):
    """The file ends inside a record (a crash while writing)."""


def _string(buf: memoryview | bytes, off: int) -> tuple[str, int]:
    n = _U32(buf, off)[0]
    end = off + 4 + n
    if end > len(buf):
        raise _Torn('string past the record end')
    return bytes(buf[off + 4 : end]).decode('utf-8'), end


def _decompress(data: bytes, compression: str, size: int) -> bytes:
    if compression == '':
        return data
    if compression == 'zstd':
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == 'lz4':
        return lz4.frame.decompress(data)
    raise BagError(f'unsupported MCAP chunk compression {compression!r}')


@dataclass
class _Schema:
    name: str
    encoding: str
    data: str


@dataclass
class _Channel:
    topic: str
    schema_id: int
    metadata: dict[str, str]
    count: int = 0


class _McapScan:
    """A linear pass over an MCAP file that needs no summary or footer.

    Yields ``(channel_id, log_time_ns, data)`` for messages on wanted topics, in
    file order, counting every message per channel. A record cut short (the
    file's end during a crash) ends the pass and sets ``truncated``. Parsing is
    done with ``struct`` on whole chunk buffers: several times faster than the
    generic readers, which matters for offline evaluation of large bags.
    """

    def __init__(self, path: Path, want_topics: set[str] | None, *, with_data: bool = True) -> None:
        self.path = path
        self.want_topics = want_topics
        self.with_data = with_data
        self.schemas: dict[int, _Schema] = {}
        self.channels: dict[int, _Channel] = {}
        self.truncated = False
        self.truncation_error = ''
        self._wanted: set[int] = set()

    def _record(self, op: int, buf: memoryview, off: int, end: int) -> None:
        """Schema and channel records (messages are handled inline)."""
        if op == _OP_SCHEMA:
            sid = _U16(buf, off)[0]
            name, o = _string(buf, off + 2)
            enc, o = _string(buf, o)
            n = _U32(buf, o)[0]
            if o + 4 + n > end:
                raise _Torn('schema data past the record end')
            self.schemas[sid] = _Schema(name, enc, bytes(buf[o + 4 : o + 4 + n]).decode('utf-8'))
        elif op == _OP_CHANNEL:
            cid, sid = _U16(buf, off)[0], _U16(buf, off + 2)[0]
            topic, o = _string(buf, off + 4)
            _, o = _string(buf, o)  # message encoding
            mlen = _U32(buf, o)[0]
            o += 4
            mend = o + mlen
            meta: dict[str, str] = {}
            while o < mend:
                k, o = _string(buf, o)
                v, o = _string(buf, o)
                meta[k] = v
            if cid not in self.channels:
                self.channels[cid] = _Channel(topic, sid, meta)
            if self.want_topics is None or topic in self.want_topics:
                self._wanted.add(cid)

    def _records(self, buf: memoryview) -> Iterator[tuple[int, int, bytes]]:
        """Records inside one chunk's (decompressed) buffer."""
        o = 0
        n = len(buf)
        channels = self.channels
        wanted = self._wanted
        with_data = self.with_data
        while o < n:
            if o + 9 > n:
                raise _Torn('record header past the chunk end')
            op, length = _REC.unpack_from(buf, o)
            body = o + 9
            end = body + length
            if end > n:
                raise _Torn('record past the chunk end')
            if op == _OP_MESSAGE:
                cid, _, log_time, _ = _MSG.unpack_from(buf, body)
                ch = channels.get(cid)
                if ch is not None:
                    ch.count += 1
                    if cid in wanted:
                        yield cid, log_time, bytes(buf[body + 22 : end]) if with_data else b''
            else:
                self._record(op, buf, body, end)
            o = end

    def __iter__(self) -> Iterator[tuple[int, int, bytes]]:
        try:
            size = self.path.stat().st_size
            with self.path.open('rb') as f:
                magic = f.read(8)
                if len(magic) < 8 and MCAP_MAGIC.startswith(magic):
                    raise _Torn('the file ends inside the MCAP magic (nothing written yet)')
                if magic != MCAP_MAGIC:
                    raise BagError(f'{self.path} is not an MCAP file (bad magic)')
                while True:
                    hdr = f.read(9)
                    if len(hdr) < 9:
                        raise _Torn('no footer (the file ends without its summary)')
                    op, length = _REC.unpack(hdr)
                    if length > size:
                        raise _Torn(f'record length {length} beyond the file size')
                    if op in (_OP_FOOTER, _OP_DATA_END):
                        return
                    body = f.read(length)
                    if len(body) < length:
                        raise _Torn('the last record is cut short')
                    buf = memoryview(body)
                    if op == _OP_CHUNK:
                        _, _, usize, _ = _CHUNK.unpack_from(buf, 0)
                        comp, o = _string(buf, 28)
                        rlen = _U64(buf, o)[0]
                        if o + 8 + rlen > length:
                            raise _Torn('chunk records past the chunk end')
                        data = bytes(buf[o + 8 : o + 8 + rlen]) if comp else buf[o + 8 : o + 8 + rlen]
                        yield from self._records(memoryview(_decompress(data, comp, usize)) if comp else data)
                    elif op == _OP_MESSAGE:
                        yield from self._records(memoryview(hdr + body))
                    else:
                        self._record(op, buf, 0, length)
        except (_Torn, struct.error, UnicodeDecodeError) as err:
            self.truncated = True
            self.truncation_error = str(err)


class BagReader:
    """Reads a bag directory (or an ``.mcap`` file), complete or crash-truncated.

    A complete bag (``metadata.yaml`` and an MCAP footer) is read in timestamp
    order through rosbags' indexed reader. Otherwise, or with ``ordered=False``,
    the file is scanned linearly (:class:`_McapScan`, faster): messages come in
    file order (for bags written by :class:`BagWriter`, the receive order) and a
    torn last record ends the scan; :attr:`truncated` says whether that happened.
    """

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        self.mcap = find_mcap(self.path)
        bagdir = self.mcap.parent
        self.indexed = (
            self.path.is_dir() and (bagdir / 'metadata.yaml').is_file() and _has_footer(self.mcap)
        )
        self.truncated = False
        self.truncation_error = ''

    def _finish(self, scan: _McapScan) -> None:
        self.truncated = scan.truncated
        self.truncation_error = scan.truncation_error

    def topics(self) -> dict[str, TopicSummary]:
        """Per-topic summary: type, message count, QoS, schema text."""
        out: dict[str, TopicSummary] = {}
        if self.indexed:
            with Reader(self.mcap.parent) as reader:
                for conn in reader.connections:
                    s = out.setdefault(
                        conn.topic,
                        TopicSummary(conn.topic, conn.msgtype, 0, list(conn.ext.offered_qos_profiles),
                                     conn.msgdef.data),
                    )
                    s.count += conn.msgcount
            return out
        scan = _McapScan(self.mcap, set(), with_data=False)
        for _ in scan:
            pass
        self._finish(scan)
        for ch in scan.channels.values():
            schema = scan.schemas.get(ch.schema_id)
            s = out.get(ch.topic)
            if s is None:
                s = out[ch.topic] = TopicSummary(
                    ch.topic,
                    schema.name if schema else '',
                    0,
                    _qos_from_channel_metadata(ch.metadata),
                    schema.data if schema else '',
                )
            s.count += ch.count
        return out

    def messages(
        self,
        topics: Iterable[str] | None = None,
        *,
        start: int | None = None,
        stop: int | None = None,
        ordered: bool = True,
    ) -> Iterator[BagMessage]:
        """Serialized messages, optionally only on ``topics`` and with start <= t < stop (ns).

        ``ordered=False`` reads a complete bag in file order too (faster; what the
        offline signal extraction uses, which sorts by time itself).
        """
        want = set(topics) if topics is not None else None
        if self.indexed and ordered:
            with Reader(self.mcap.parent) as reader:
                conns = [c for c in reader.connections if want is None or c.topic in want]
                if not conns:
                    return
                for conn, ts, data in reader.messages(connections=conns, start=start, stop=stop):
                    yield BagMessage(conn.topic, conn.msgtype, ts, data)
            return
        scan = _McapScan(self.mcap, want)
        names: dict[int, tuple[str, str]] = {}
        for cid, ts, data in scan:
            if (start is not None and ts < start) or (stop is not None and ts >= stop):
                continue
            name = names.get(cid)
            if name is None:
                ch = scan.channels[cid]
                schema = scan.schemas.get(ch.schema_id)
                name = names[cid] = (ch.topic, schema.name if schema else '')
            yield BagMessage(name[0], name[1], ts, data)
        self._finish(scan)


def read_bag(
    path: Path | str,
    topics: Iterable[str] | None = None,
    *,
    start: int | None = None,
    stop: int | None = None,
    ordered: bool = True,
) -> Iterator[BagMessage]:
    """Iterate (topic, msgtype, timestamp_ns, cdr_bytes) of a bag, complete or truncated.

    ``start``/``stop`` select start <= timestamp < stop (ns); ``ordered=False``
    gives file order (faster; see :meth:`BagReader.messages`).
    """
    yield from BagReader(path).messages(topics, start=start, stop=stop, ordered=ordered)


def read_bag_decoded(
    path: Path | str,
    topics: Iterable[str] | None = None,
    *,
    types: MessageTypes | None = None,
) -> Iterator[DecodedMessage]:
    """Iterate decoded messages (rosbags dataclasses) of a bag.

    Types unknown to ``types`` (default: rosbags' Jazzy typestore) are taken from
    the schemas stored in the bag, so bags of other interface packages decode too.
    """
    reader = BagReader(path)
    mt = types if types is not None else MessageTypes(search_roots=[], source_roots=[])
    for summary in reader.topics().values():
        if summary.msgtype and summary.msgtype not in mt.typestore.fielddefs and summary.msgdef:
            mt.register_definition(summary.msgtype, summary.msgdef)
    deser = mt.typestore.deserialize_cdr
    for m in reader.messages(topics):
        yield DecodedMessage(m.topic, m.msgtype, m.timestamp, deser(m.data, m.msgtype))


# ============================================================================ recovery


def reindex(path: Path | str, *, keep_original: bool = False) -> Path:
    """Make a crash-truncated bag complete again: MCAP summary + ``metadata.yaml``.

    Every complete message of the bag's MCAP file is copied (same topics, types,
    schema texts, QoS profiles, timestamps, payloads) into a new, finalised MCAP
    file that replaces the damaged one; ``metadata.yaml`` gets the counts.

    Args:
        path: the bag directory.
        keep_original: keep the damaged file as ``<name>.mcap.truncated``.

    Returns:
        The path of the new ``.mcap`` file.

    Raises:
        BagError: not a bag directory, or the bag is complete already.
    """
    bag = Path(path)
    if not bag.is_dir():
        raise BagError(f'{bag} is not a bag directory')
    old = find_mcap(bag)
    reader = BagReader(bag)
    if reader.indexed:
        raise BagError(f'{bag} is complete already (metadata.yaml and MCAP footer present)')
    summaries = reader.topics()
    tmp_root = bag.parent / f'.{bag.name}.reindex-{os.getpid()}'
    if os.path.lexists(tmp_root):
        raise BagError(f'{tmp_root} is in the way; remove it')
    tmp_root.mkdir()
    try:
        types = MessageTypes(search_roots=[], source_roots=[])
        writer = BagWriter(tmp_root / bag.name, types=types, flush_period=math.inf)
        try:
            writer._writer.set_custom_data('bihap.reindexed_from', old.name)  # noqa: SLF001
            for s in summaries.values():
                if not s.msgtype:
                    continue
                try:
                    rihs01 = _rihs01_for(types, s.msgtype, s.msgdef)
                except MessageDefinitionError:
                    rihs01 = ''
                writer.add_topic(s.topic, s.msgtype, s.qos, msgdef=s.msgdef, rihs01=rihs01 or 'RIHS01_' + '0' * 64)
            for m in BagReader(bag).messages():
                if m.topic in writer.topics:
                    writer.write(m.topic, m.timestamp, m.data)
        except BaseException:
            writer.abort()
            raise
        writer.close()
        new_mcap = tmp_root / bag.name / f'{bag.name}.mcap'
        target = bag / new_mcap.name
        if keep_original:
            old.rename(old.with_name(old.name + '.truncated'))
        elif old != target:
            old.unlink()
        os.replace(new_mcap, target)
        os.replace(tmp_root / bag.name / 'metadata.yaml', bag / 'metadata.yaml')
        return target
    finally:
        shutil.rmtree(tmp_root, ignore_errors=True)


def _rihs01_for(types: MessageTypes, msgtype: str, msgdef: str) -> str:
    types.register_definition(msgtype, msgdef)
    return types.typestore.hash_rihs01(msgtype)
