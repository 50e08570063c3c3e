"""
Write rosbag2 directories without ROS: serialized messages in, a closed bag out.

``BagWriter`` produces a standard rosbag2 directory: ``<name>/<name>.mcap`` plus
``metadata.yaml``, rosbag2 format version 9, MCAP storage, the layout ``ros2 bag record -s
mcap`` makes on Jazzy. The bytes are stored exactly as they came over DDS (CDR), with the
message definitions and RIHS01 type hashes of ``bag_types`` (rosbags' Jazzy typestore), so
``ros2 bag info/play``, Foxglove, ``rosbags`` and the ``mcap`` + ``mcap-ros2-support`` readers
decode them.

Crash safety (rosbags 0.11.9, see ``BagWriter.flush``): rosbags keeps the current MCAP chunk in
memory and writes it only when it exceeds 1 MiB (a constant, not an option), and it writes the
MCAP summary and ``metadata.yaml`` only in ``close()``. At 10 Hz x a few KiB per message that
chunk holds minutes of data, all lost on SIGKILL. The writer therefore closes the pending chunk
and flushes the file to the OS every ``flush_period_s`` (1 s): a SIGKILL then loses at most the
last period (the OS keeps what was written; only a power cut or kernel crash could lose more,
which fsync would address). A bag whose writer was killed has no MCAP footer and no
``metadata.yaml``; ``bag_recovery.recover_bag`` copies every complete chunk into a new, closed
bag (``python -m legible_nav bag recover DIR``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
import time
from typing import Any
import warnings

from legible_nav.recording.bag_errors import BagError, BagExistsError
from legible_nav.recording.bag_types import JAZZY_TYPESTORE, require_known_type
from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError


#: rosbag2 metadata format version written (Jazzy's rosbag2 writes 9 too).
BAG_FORMAT_VERSION = 9
#: Seconds of data a SIGKILL may lose at most (plus what DDS had not delivered yet).
DEFAULT_FLUSH_PERIOD_S = 1.0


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
            require_known_type(msgtype)
            connection = self._writer.add_connection(
                topic, msgtype, typestore=JAZZY_TYPESTORE,
                offered_qos_profiles=list(offered_qos))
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
