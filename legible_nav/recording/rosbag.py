"""
rosbag2 directories without ROS: write serialized messages, read decoded ones, recover.

Only the ``rosbags`` package is used (no rclpy), so the offline analysis runs anywhere.

Writing (``BagWriter``) produces a standard rosbag2 directory: ``<name>/<name>.mcap`` plus
``metadata.yaml``, rosbag2 format version 9, MCAP storage, the layout ``ros2 bag record -s
mcap`` makes on Jazzy. The bytes are stored exactly as they came over DDS (CDR), with the
message definitions and RIHS01 type hashes of rosbags' ROS 2 Jazzy typestore, so ``ros2 bag
info/play``, Foxglove, ``rosbags`` and the ``mcap`` + ``mcap-ros2-support`` readers decode
them. Those hashes equal the ones rclpy Jazzy advertises for every type the nodes use
(checked by the tests).

Crash safety (measured with rosbags 0.11.9, see ``BagWriter.flush``): rosbags keeps the
current MCAP chunk in memory and writes it only when it exceeds 1 MiB (a constant, not an
option), and it writes the MCAP summary and ``metadata.yaml`` only in ``close()``. At
10 Hz x a few KiB per message that chunk holds minutes of data, all lost on SIGKILL. The
writer therefore closes the pending chunk and flushes the file to the OS every
``flush_period_s`` (1 s): a SIGKILL then loses at most the last period (the OS keeps what
was written; only a power cut or kernel crash could lose more, which fsync would address).
A bag whose writer was killed has no MCAP footer and no ``metadata.yaml``; rosbags refuses
such a file, the streaming MCAP reader reads its complete chunks, and ``recover_bag`` copies
every complete chunk into a new, closed bag (``python -m legible_nav bag recover DIR``).

Reading (``read_bag``) opens ours or any ``ros2 bag record`` directory (MCAP or sqlite3,
format versions 1-9) and decodes each topic with the definitions embedded in the bag, or the
Jazzy typestore when the bag carries none. A topic that cannot be decoded is reported in
``BagContents.undecodable`` instead of failing the whole bag.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
import struct
import sys
import time
from typing import Any
import warnings

from rosbags.interfaces import (Connection, MessageDefinitionFormat, Qos, QosDurability,
                                QosHistory, QosLiveliness, QosReliability, QosTime)
from rosbags.rosbag2 import Reader, StoragePlugin, Writer, WriterError
from rosbags.typesys import get_types_from_idl, get_types_from_msg, get_typestore, Stores
from rosbags.typesys.store import Typestore


#: rosbag2 metadata format version written (Jazzy's rosbag2 writes 9 too).
BAG_FORMAT_VERSION = 9
#: Seconds of data a SIGKILL may lose at most (plus what DDS had not delivered yet).
DEFAULT_FLUSH_PERIOD_S = 1.0

_JAZZY = get_typestore(Stores.ROS2_JAZZY)
_MCAP_MAGIC = b'\x89MCAP0\r\n'


class BagError(Exception):
    """A bag cannot be written, read or recovered as asked."""


class BagExistsError(BagError, FileExistsError):
    """The output directory exists already; bags are never overwritten."""


class UnknownMessageTypeError(BagError, ValueError):
    """The message type has no definition in rosbags' ROS 2 Jazzy typestore."""


def is_known_type(msgtype: str) -> bool:
    """Whether the Jazzy typestore defines msgtype (e.g. ``'nav_msgs/msg/Odometry'``)."""
    return msgtype in _JAZZY.fielddefs


def type_hash(msgtype: str) -> str:
    """Return the RIHS01 type hash of msgtype in the Jazzy typestore (as rclpy prints it)."""
    _require_known(msgtype)
    return _JAZZY.hash_rihs01(msgtype)


def _require_known(msgtype: str) -> None:
    if not is_known_type(msgtype):
        raise UnknownMessageTypeError(
            f'message type {msgtype!r} is not in the ROS 2 Jazzy typestore of rosbags; '
            "expected a name like 'nav_msgs/msg/Odometry' from a standard interface package")


def _qos_time(nanoseconds: int) -> QosTime:
    return QosTime(int(nanoseconds) // 1_000_000_000, int(nanoseconds) % 1_000_000_000)


def make_qos(reliability: str = 'reliable', durability: str = 'volatile', *,
             history: str = 'keep_last', depth: int = 10, deadline_ns: int = 0,
             lifespan_ns: int = 0, liveliness: str = 'automatic',
             liveliness_lease_duration_ns: int = 0,
             avoid_ros_namespace_conventions: bool = False) -> Qos:
    """
    Describe one publisher's offered QoS for ``offered_qos_profiles`` in the bag.

    Policy names are the lower-case rosbag2 names (``'reliable'``, ``'best_effort'``,
    ``'transient_local'``, ``'volatile'``, ``'keep_last'``, ``'keep_all'``, ...); durations
    are nanoseconds, 0 meaning the ROS default (unset).
    """
    def policy(enum: Any, name: str, what: str) -> Any:
        try:
            return enum[name.upper()]
        except KeyError:
            allowed = ', '.join(m.name.lower() for m in enum)
            raise ValueError(f'QoS {what} {name!r} is not one of: {allowed}') from None

    if depth < 0:
        raise ValueError(f'QoS depth must be >= 0, got {depth}')
    return Qos(policy(QosHistory, history, 'history'), int(depth),
               policy(QosReliability, reliability, 'reliability'),
               policy(QosDurability, durability, 'durability'),
               _qos_time(deadline_ns), _qos_time(lifespan_ns),
               policy(QosLiveliness, liveliness, 'liveliness'),
               _qos_time(liveliness_lease_duration_ns), bool(avoid_ros_namespace_conventions))


class BagWriter:
    """
    Write CDR-serialized messages to a new rosbag2 directory (MCAP, format version 9).

    The directory is created at once (refusing an existing path) and ``close()`` writes the
    MCAP summary and ``metadata.yaml``; it is safe to call twice. Use as a context manager
    or call ``close()`` in a ``finally``.

    Parameters
    ----------
    path
        The bag directory to create (its parents are created as needed).
    flush_period_s
        Close the pending MCAP chunk and flush it to the OS when it holds messages older than
        this many seconds (checked on every ``write`` and ``flush_if_due``); None disables the
        early flush (rosbags then writes chunks of 1 MiB).

    """

    def __init__(self, path: str | Path, *,
                 flush_period_s: float | None = DEFAULT_FLUSH_PERIOD_S) -> None:
        self.path = Path(path)
        if flush_period_s is not None and not flush_period_s > 0:
            raise ValueError(f'flush_period_s must be > 0 (or None), got {flush_period_s}')
        if self.path.exists():
            raise BagExistsError(f'bag directory {self.path} exists already; refusing to '
                                 'overwrite it (choose a new path or remove the old bag)')
        self.flush_period_s = flush_period_s
        self._writer = Writer(self.path, version=BAG_FORMAT_VERSION,
                              storage_plugin=StoragePlugin.MCAP)
        try:
            self._writer.open()
        except WriterError as err:
            raise BagError(str(err)) from None
        self._connections: dict[str, Connection] = {}
        self._counts: dict[str, int] = {}
        self._closed = False
        self._oldest_unflushed: float | None = None
        storage = self._writer.storage
        # rosbags has no public flush: these are McapWriter internals (rosbags 0.10-0.11).
        self._can_flush = all(hasattr(storage, a) for a in ('chunk', 'close_chunk', 'bio'))
        if flush_period_s is not None and not self._can_flush:
            warnings.warn('this rosbags version offers no way to flush MCAP chunks early; '
                          'a killed recorder loses up to 1 MiB of messages', RuntimeWarning,
                          stacklevel=2)

    @property
    def closed(self) -> bool:
        """Whether ``close()`` has run."""
        return self._closed

    @property
    def topics(self) -> dict[str, str]:
        """Topic name -> message type of every added topic."""
        return {t: c.msgtype for t, c in self._connections.items()}

    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far, per topic."""
        return dict(self._counts)

    def add_topic(self, topic: str, msgtype: str, *, offered_qos: Sequence[Qos] = (),
                  msgdef: str | None = None, rihs01: str | None = None) -> None:
        """
        Add a topic (fully qualified name) carrying msgtype, with its publishers' QoS.

        The message definition and type hash come from the Jazzy typestore unless both
        ``msgdef`` (ros2msg text as rosbag2 stores it) and ``rihs01`` are given.
        """
        self._check_open()
        if not topic or not isinstance(topic, str):
            raise ValueError(f'topic name must be a non-empty string, got {topic!r}')
        if topic in self._connections:
            raise BagError(f'topic {topic} was added to {self.path} already')
        if (msgdef is None) != (rihs01 is None):
            raise ValueError('give both msgdef and rihs01, or neither')
        if msgdef is None:
            _require_known(msgtype)
            connection = self._writer.add_connection(
                topic, msgtype, typestore=_JAZZY, offered_qos_profiles=list(offered_qos))
        else:
            connection = self._writer.add_connection(
                topic, msgtype, msgdef=msgdef, rihs01=rihs01,
                offered_qos_profiles=list(offered_qos))
        self._connections[topic] = connection
        self._counts[topic] = 0

    def write(self, topic: str, timestamp_ns: int, data: bytes | bytearray | memoryview) -> None:
        """Append one serialized message received at timestamp_ns (ns since the epoch)."""
        self._check_open()
        connection = self._connections.get(topic)
        if connection is None:
            raise BagError(f'topic {topic} was not added to {self.path}; call add_topic first')
        if int(timestamp_ns) < 0:
            raise ValueError(f'timestamp must be >= 0 ns, got {timestamp_ns}')
        self._writer.write(connection, int(timestamp_ns), bytes(data))
        self._counts[topic] += 1
        if self._oldest_unflushed is None:
            self._oldest_unflushed = time.monotonic()
        self.flush_if_due()

    def flush_if_due(self) -> bool:
        """Flush if the oldest unflushed message is flush_period_s old; True if flushed."""
        if (self._closed or self.flush_period_s is None or self._oldest_unflushed is None
                or time.monotonic() - self._oldest_unflushed < self.flush_period_s):
            return False
        self.flush()
        return True

    def flush(self) -> None:
        """
        Write the pending chunk (if it holds messages) and flush the file to the OS.

        The file stays a valid MCAP prefix: a streaming reader (and ``recover_bag``) reads
        every message written before the last flush even if the process dies now.
        """
        self._check_open()
        self._oldest_unflushed = None
        if not self._can_flush:
            return
        storage: Any = self._writer.storage
        # Only a chunk with messages: an empty one would carry a bogus time range.
        if storage.chunk.msgs:
            storage.close_chunk()
        storage.bio.flush()

    def close(self) -> dict[str, int]:
        """Write the MCAP summary and metadata.yaml (once); return the message counts."""
        if not self._closed:
            self._closed = True
            self._writer.close()
        return self.counts

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f'bag {self.path} is closed')

    def __enter__(self) -> BagWriter:
        """Return self (the bag is open already)."""
        return self

    def __exit__(self, *exc: object) -> None:
        """Close the bag, also after an error, so what was written stays readable."""
        self.close()


@dataclass(frozen=True)
class BagMessage:
    """
    One recorded message: bag timestamp, raw CDR bytes and (if decodable) the message.

    ``message`` is a rosbags dataclass with the fields of the ROS message (``msg.pose.pose.
    position.x`` works as with rclpy messages), or None when the topic is undecodable.
    """

    topic: str
    msgtype: str
    timestamp_ns: int
    data: bytes
    message: Any


@dataclass(frozen=True)
class TopicSummary:
    """A topic as the bag describes it."""

    name: str
    msgtype: str
    message_count: int
    offered_qos: tuple[Qos, ...]


@dataclass
class BagContents:
    """Everything ``read_bag`` found: topics, messages per topic in time order, problems."""

    path: Path
    start_time_ns: int
    end_time_ns: int
    topics: dict[str, TopicSummary] = field(default_factory=dict)
    messages: dict[str, list[BagMessage]] = field(default_factory=dict)
    undecodable: dict[str, str] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    def decoded(self, topic: str) -> list[Any]:
        """Return the decoded messages of topic (empty if the topic is absent)."""
        return [m.message for m in self.messages.get(topic, [])]

    def timestamps_ns(self, topic: str) -> list[int]:
        """Return the bag timestamps of topic's messages."""
        return [m.timestamp_ns for m in self.messages.get(topic, [])]


def _types_from_definition(connection: Connection) -> dict[str, Any]:
    """Parse the message definition a bag embeds for one connection (rosbags' format)."""
    fmt, text = connection.msgdef.format, connection.msgdef.data
    if fmt == MessageDefinitionFormat.MSG:
        return dict(get_types_from_msg(text, connection.msgtype))
    typs: dict[str, Any] = {}
    sep = '=' * 80 + '\n'
    if text.startswith(f'{sep}IDL: '):
        for part in text.split(sep)[1:]:
            typs.update(get_types_from_idl(part.split('\n', 1)[1]))
    else:
        typs.update(get_types_from_idl(text))
    return typs


class _Decoders:
    """Chooses a typestore per connection: embedded definition first, else Jazzy's."""

    def __init__(self) -> None:
        self._stores: dict[tuple[str, str], Typestore] = {}

    def store_for(self, connection: Connection, notes: list[str]) -> Typestore | None:
        """Return a typestore that decodes connection's messages, or None (reason in notes)."""
        msgtype, digest = connection.msgtype, connection.digest
        candidates: list[Typestore] = []
        if connection.msgdef.format != MessageDefinitionFormat.NONE and connection.msgdef.data:
            key = (msgtype, connection.msgdef.data)
            if key not in self._stores:
                try:
                    store = get_typestore(Stores.EMPTY)
                    store.register(_types_from_definition(connection))
                    self._stores[key] = store
                except Exception as err:  # noqa: B902 - rosbags raises several parser errors
                    text = ' '.join(str(err).split())
                    notes.append(f'embedded definition of {msgtype} does not parse: '
                                 f'{text[:160]}')
            if key in self._stores:
                candidates.append(self._stores[key])
        if is_known_type(msgtype):
            candidates.append(_JAZZY)
        if not candidates:
            notes.append(f'no usable definition of {msgtype} (none embedded in the bag that '
                         'parses, none in the Jazzy typestore)')
            return None
        if digest and digest.startswith('RIHS01_'):
            for store in candidates:
                try:
                    if store.hash_rihs01(msgtype) == digest:
                        return store
                except Exception:  # noqa: B902 - hashing an incomplete definition fails
                    continue
            notes.append(f'no definition of {msgtype} matches the type hash {digest}; '
                         'decoding with the closest one')
        return candidates[0]


def _open_reader(path: Path) -> Reader:
    if not path.exists():
        raise BagError(f'bag {path} does not exist')
    if path.is_dir() and not (path / 'metadata.yaml').exists():
        raise BagError(f'{path} has no metadata.yaml: not a closed rosbag2 directory (was the '
                       f'recorder killed? try: python -m legible_nav bag recover {path})')
    try:
        reader = Reader(path)
        reader.open()
    except Exception as err:  # noqa: B902 - ReaderError, YAML and storage errors
        raise BagError(f'cannot open bag {path}: {err}') from None
    return reader


def _iter_messages(path: Path, topics: Iterable[str] | None, notes: list[str],
                   undecodable: dict[str, str]) -> Iterator[BagMessage]:
    wanted = None if topics is None else set(topics)
    reader = _open_reader(path)
    try:
        decoders = _Decoders()
        connections = [c for c in reader.connections if wanted is None or c.topic in wanted]
        stores: dict[int, Typestore | None] = {}
        for connection in connections:
            reasons: list[str] = []
            stores[connection.id] = decoders.store_for(connection, reasons)
            for reason in reasons:
                note = f'{connection.topic}: {reason}'
                if note not in notes:
                    notes.append(note)
            if stores[connection.id] is None:
                undecodable[connection.topic] = reasons[-1]
        for connection, timestamp, raw in reader.messages(connections=connections):
            store = stores[connection.id]
            message = None
            if store is not None:
                try:
                    message = store.deserialize_cdr(raw, connection.msgtype)
                except Exception as err:  # noqa: B902 - SerdeError, struct errors, ...
                    reason = f'cannot decode {connection.msgtype}: {err}'
                    undecodable.setdefault(connection.topic, reason)
                    notes.append(f'{connection.topic} at {timestamp} ns: {reason}')
            yield BagMessage(connection.topic, connection.msgtype, timestamp, bytes(raw),
                             message)
    finally:
        reader.close()


def iter_bag(path: str | Path, topics: Iterable[str] | None = None,
             notes: list[str] | None = None) -> Iterator[BagMessage]:
    """
    Yield the messages of a rosbag2 directory (or .mcap/.db3 file) in time order.

    Messages that cannot be decoded come with ``message=None``; the reasons (and other
    warnings) are appended to notes when given.
    """
    return _iter_messages(Path(path), topics, [] if notes is None else notes, {})


def read_bag(path: str | Path, topics: Iterable[str] | None = None) -> BagContents:
    """Read a bag into decoded messages per topic (all topics, or the given ones)."""
    path = Path(path)
    reader = _open_reader(path)
    try:
        contents = BagContents(path, reader.start_time, reader.end_time)
        for name, info in reader.topics.items():
            qos = tuple(q for c in info.connections for q in c.ext.offered_qos_profiles)
            contents.topics[name] = TopicSummary(name, info.msgtype or '', info.msgcount, qos)
    finally:
        reader.close()
    for item in _iter_messages(path, topics, contents.warnings, contents.undecodable):
        contents.messages.setdefault(item.topic, []).append(item)
    return contents


# --- recovery of a bag whose writer was killed ---------------------------------------------

@dataclass(frozen=True)
class RecoveryResult:
    """What ``recover_bag`` salvaged."""

    source: Path
    output: Path
    counts: dict[str, int]
    discarded_bytes: int
    source_was_closed: bool


def _u16(b: bytes, o: int) -> tuple[int, int]:
    return struct.unpack_from('<H', b, o)[0], o + 2


def _u32(b: bytes, o: int) -> tuple[int, int]:
    return struct.unpack_from('<I', b, o)[0], o + 4


def _u64(b: bytes, o: int) -> tuple[int, int]:
    return struct.unpack_from('<Q', b, o)[0], o + 8


def _string(b: bytes, o: int) -> tuple[str, int]:
    n, o = _u32(b, o)
    return b[o:o + n].decode(), o + n


def _complete_records(data: bytes, start: int) -> Iterator[tuple[int, bytes, int]]:
    """Yield (opcode, body, end offset) of each complete MCAP record from start on."""
    offset = start
    while offset + 9 <= len(data):
        opcode = data[offset]
        length = struct.unpack_from('<Q', data, offset + 1)[0]
        end = offset + 9 + length
        if end > len(data):
            return
        yield opcode, data[offset + 9:end], end
        offset = end


def _decompress(compression: str, payload: bytes, size: int) -> bytes:
    if compression == '':
        return payload
    if compression == 'zstd':
        if sys.version_info >= (3, 14):
            from compression import zstd
        else:
            from backports import zstd
        return zstd.decompress(payload)
    if compression == 'lz4':
        import lz4.frame
        return lz4.frame.decompress(payload)
    raise BagError(f'unsupported MCAP chunk compression {compression!r}')


@dataclass
class _Scan:
    """What one MCAP file holds up to its last complete record."""

    schemas: dict[int, tuple[str, str, str]] = field(default_factory=dict)
    channels: dict[int, tuple[str, int, bytes]] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)
    complete: bool = False
    discarded_bytes: int = 0


def _scan_records(records: Iterable[tuple[int, bytes, int]], scan: _Scan) -> bool:
    """Collect schemas, channels and messages; False at the end of the data section."""
    for opcode, body, _ in records:
        if opcode == 0x03:  # schema: id, name, encoding, data
            sid, o = _u16(body, 0)
            name, o = _string(body, o)
            encoding, o = _string(body, o)
            n, o = _u32(body, o)
            scan.schemas[sid] = (name, encoding, body[o:o + n].decode())
        elif opcode == 0x04:  # channel: id, schema id, topic, encoding, metadata map
            cid, o = _u16(body, 0)
            sid, o = _u16(body, o)
            topic, o = _string(body, o)
            _, o = _string(body, o)
            n, o = _u32(body, o)
            scan.channels[cid] = (topic, sid, body[o:o + n])
        elif opcode == 0x05:  # message: channel, sequence, log time, publish time, data
            cid, o = _u16(body, 0)
            log_time = struct.unpack_from('<Q', body, o + 4)[0]
            scan.messages.append((cid, log_time, body[o + 20:]))
        elif opcode in (0x0F, 0x02):  # data end, footer: the summary that follows repeats
            return False
    return True


def _channel_qos(metadata: bytes) -> list[Qos]:
    """Parse the offered QoS rosbag2 keeps in a channel's metadata map."""
    from rosbags.rosbag2.metadata import parse_qos
    o = 0
    while o < len(metadata):
        key, o = _string(metadata, o)
        value, o = _string(metadata, o)
        if key == 'offered_qos_profiles':
            try:
                return parse_qos(value)
            except Exception:  # noqa: B902 - QoS is informative; never lose data over it
                return []
    return []


def _scan_mcap(path: Path) -> _Scan:
    data = path.read_bytes()
    if len(data) < len(_MCAP_MAGIC) and _MCAP_MAGIC.startswith(data):
        return _Scan(discarded_bytes=len(data))  # killed before its first flush
    if not data.startswith(_MCAP_MAGIC):
        raise BagError(f'{path} is not an MCAP file (bad magic)')
    scan = _Scan(complete=len(data) > 2 * len(_MCAP_MAGIC) and data.endswith(_MCAP_MAGIC))
    valid_end = len(_MCAP_MAGIC)
    for opcode, body, end in _complete_records(data, valid_end):
        if opcode == 0x06:  # chunk: times, sizes, crc, compression, records
            compression, o = _string(body, 28)
            size, o = _u64(body, o)
            try:
                inner = _decompress(compression, body[o:o + size], size)
            except Exception:  # noqa: B902 - a torn chunk ends the usable data
                break
            if not _scan_records(_complete_records(inner, 0), scan):
                break
        elif not _scan_records([(opcode, body, end)], scan):
            valid_end = len(data)
            break
        valid_end = end
    scan.discarded_bytes = 0 if scan.complete else len(data) - valid_end
    return scan


def _definition_hash(msgtype: str, msgdef: str) -> str:
    if is_known_type(msgtype) and _JAZZY.generate_msgdef(msgtype, ros_version=2)[0] == msgdef:
        return _JAZZY.hash_rihs01(msgtype)
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(msgdef, msgtype))
    return store.hash_rihs01(msgtype)


def recover_bag(source: str | Path, output: str | Path | None = None) -> RecoveryResult:
    """
    Copy every complete message of a killed recorder's MCAP bag into a new, closed bag.

    The source is left untouched; output defaults to ``<source>_recovered``. Messages
    after the last complete chunk (at most the writer's flush period) are gone.
    """
    source = Path(source)
    files = [source] if source.is_file() else sorted(source.glob('*.mcap'))
    if not files:
        raise BagError(f'{source} holds no .mcap file to recover')
    out = Path(output) if output is not None else source.with_name(source.name + '_recovered')
    scans = [_scan_mcap(f) for f in files]
    counts: dict[str, int] = {}
    with BagWriter(out, flush_period_s=None) as bag:
        for scan in scans:
            added: dict[int, str] = {}
            for cid, (topic, sid, metadata) in sorted(scan.channels.items()):
                name, schema_encoding, msgdef = scan.schemas.get(sid, ('', '', ''))
                if topic in bag.topics or not name:
                    added[cid] = topic if bag.topics.get(topic) == name else ''
                    continue
                qos = _channel_qos(metadata)
                if schema_encoding == 'ros2msg' and msgdef:
                    bag.add_topic(topic, name, offered_qos=qos, msgdef=msgdef,
                                  rihs01=_definition_hash(name, msgdef))
                else:
                    bag.add_topic(topic, name, offered_qos=qos)
                added[cid] = topic
            for cid, log_time, payload in scan.messages:
                topic = added.get(cid, '')
                if topic:
                    bag.write(topic, log_time, payload)
        counts = bag.close()
    return RecoveryResult(source, out, counts, sum(s.discarded_bytes for s in scans),
                          all(s.complete for s in scans))


# --- command line ---------------------------------------------------------------------------

def _print_info(path: Path) -> None:
    contents = read_bag(path)
    duration = max(0, contents.end_time_ns - contents.start_time_ns) / 1e9
    print(f'{path}: {sum(t.message_count for t in contents.topics.values())} messages, '
          f'{duration:.3f} s')
    for name, topic in sorted(contents.topics.items()):
        flag = '  (undecodable)' if name in contents.undecodable else ''
        print(f'  {name}  {topic.msgtype}  {topic.message_count}{flag}')
    for note in contents.warnings:
        print(f'  warning: {note}')


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m legible_nav bag info BAG`` / ``recover BAG [-o OUT]``."""
    parser = argparse.ArgumentParser(prog='python -m legible_nav.recording.rosbag',
                                     description='Inspect or recover rosbag2 directories.')
    sub = parser.add_subparsers(dest='command', required=True)
    info = sub.add_parser('info', help='topics, types and message counts of a bag')
    info.add_argument('bag', type=Path)
    recover = sub.add_parser('recover', help="rebuild a killed recorder's bag into a new one")
    recover.add_argument('bag', type=Path)
    recover.add_argument('-o', '--output', type=Path, default=None,
                         help='new bag directory (default: BAG_recovered)')
    args = parser.parse_args(argv)
    try:
        if args.command == 'info':
            _print_info(args.bag)
        else:
            result = recover_bag(args.bag, args.output)
            total = sum(result.counts.values())
            print(f'recovered {total} messages into {result.output} '
                  f'({result.discarded_bytes} trailing bytes of a torn chunk discarded)')
            for topic, count in sorted(result.counts.items()):
                print(f'  {topic}  {count}')
    except BagError as err:
        print(f'error: {err}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
