"""
Recover a killed recorder's bag: every complete MCAP chunk copied into a new, closed bag.

A writer killed by SIGKILL (or a crash) leaves an MCAP file without its summary and footer
and a directory without ``metadata.yaml``; rosbags refuses such a file. ``recover_bag`` parses
the MCAP records itself (schemas, channels, messages, chunks), stops at the first torn record
and writes what came before to a new bag with ``BagWriter``, with the same topics, message
definitions, type hashes and offered QoS (``python -m legible_nav bag recover DIR``).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
import struct
import sys

from legible_nav.recording.bag_errors import BagError
from legible_nav.recording.bag_types import definition_hash
from legible_nav.recording.bag_writer import BagWriter
from rosbags.interfaces import Qos
from rosbags.rosbag2.metadata import parse_qos


_MCAP_MAGIC = b'\x89MCAP0\r\n'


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
    # The codecs are imported only for a compressed chunk: optional packages that our own
    # writer never needs (it writes uncompressed chunks), only other tools' bags.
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
                                  rihs01=definition_hash(name, msgdef))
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
