"""
Read rosbag2 directories without ROS: every message with its bytes and, if possible, decoded.

Only the ``rosbags`` package is used (no rclpy), so the offline analysis runs anywhere.
``read_bag`` opens ours (``bag_writer``) or any ``ros2 bag record`` directory (MCAP or
sqlite3, format versions 1-9) and decodes each topic with the definitions embedded in the
bag, or the Jazzy typestore when the bag carries none. A topic that cannot be decoded is
reported in ``BagContents.undecodable`` instead of failing the whole bag. A killed
recorder's directory (no ``metadata.yaml``) is refused with a pointer to
``python -m legible_nav bag recover``.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from legible_nav.recording.bag_errors import BagError
from legible_nav.recording.bag_types import is_known_type, JAZZY_TYPESTORE
from rosbags.interfaces import Connection, MessageDefinitionFormat, Qos
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_types_from_idl, get_types_from_msg, get_typestore, Stores
from rosbags.typesys.store import Typestore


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
            candidates.append(JAZZY_TYPESTORE)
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
