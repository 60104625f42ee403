"""Episode bags in rosbag2 layout (a directory with metadata.yaml and one .mcap file).

rosbags' Writer (bag version 9) writes metadata.yaml and the message definitions of vs_graph.typestore,
so every reader (rosbags, mcap + mcap-ros2-support, rosbag2) decodes a bag from the bag alone; the
MCAP file itself is written by ``McapStorage`` (a rosbags storage plugin): mcap's records, byte for
byte what mcap's Writer writes, each message's own records packed in one go; its ``flush()`` closes
the chunk in progress and writes it out. The payloads are the CDR bytes rclpy serialises. A bag is flushed after the episode's description and then every
``MEASUREMENTS_PER_CHUNK`` measurements, so a recorder killed with SIGKILL leaves a file that reads up
to its last flushed measurement (no footer, no summary, no metadata.yaml: ``vs-bag`` reads it as cut
short). A bag is closed when its episode halts: metadata.yaml and the MCAP footer are written then,
so a finished episode's bag survives a later kill of the node.
"""

from __future__ import annotations

import functools
import re
import shutil
import struct
import zlib
from pathlib import Path

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Metadata, MetadataIndex, Schema,
                          Statistics, SummaryOffset)
from mcap.writer import LIBRARY_IDENTIFIER, MCAP0_MAGIC
from rosbags.interfaces import Connection, MessageDefinitionFormat
from rosbags.rosbag2 import CompressionMode, StoragePlugin, Writer

from vs_graph.typestore import project_typestore

MEASUREMENTS_PER_CHUNK = 8
"""Measurements per MCAP chunk: the most a recorder killed mid-episode loses (benchmarks/README.md,
"The recorder", for what a chunk costs)."""
CHUNK_BYTES = 1024 * 1024
"""A chunk closes once its records exceed this many bytes (mcap's Writer's default chunk_size)."""
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
"""A Message record up to its data: opcode, record length, channel id, sequence, log time, publish time."""
_MESSAGE_FIELDS = _MESSAGE_HEAD.size - 9
_MESSAGE = int(Opcode.MESSAGE)
_INDEX_HEAD = struct.Struct("<BQHI")
"""A MessageIndex record up to its entries: opcode, record length, channel id, entries' length."""
_FOOTER_HEAD = struct.Struct("<BQQQ")


def ros_type_name(msg_or_type) -> str:
    """'pkg/msg/Name' of an rclpy message class or instance."""
    cls = msg_or_type if isinstance(msg_or_type, type) else type(msg_or_type)
    module = cls.__module__.split(".")
    return f"{module[0]}/{module[1]}/{cls.__name__}"


def bag_name(method: str, task: str, value: float, noise_px: float, depth_mode: str, trial: int) -> str:
    """``<method>_<task>_<value>_<noise>_<depth>_<trial>``: one name per episode of a sweep."""
    name = f"{method}_{task}_{value:g}_{noise_px:g}_{depth_mode}_{trial}"
    return re.sub(r"[^A-Za-z0-9._+-]", "-", name)


def _is_bag(path: Path) -> bool:
    return path.is_dir() and all(p.name == "metadata.yaml" or p.suffix == ".mcap" for p in path.iterdir())


class McapStorage:
    """rosbags' storage-plugin protocol (``rosbags.rosbag2.Writer.STORAGE_PLUGINS``) writing
    ``<bag>/<bag name>.mcap`` itself: the bytes mcap's Writer (chunked, CRCs, every index, the summary,
    chunks of at most ``CHUNK_BYTES``) writes for the same calls (tests/test_bag_writer.py compares
    them), chunks compressed with zstd in rosbags' ``storage`` mode, else not.

    The records are mcap's (``mcap.records``) but for the two of every message: its Message record and
    its entry of the chunk's MessageIndex, packed here in one go (mcap's Writer makes about ten Python
    calls of them: the recorder cost three times as much, benchmarks/README.md, "The metrics node per
    step, second round"). ``write_many`` takes one timestamp's messages at once."""

    def __init__(self, path: Path, compression: CompressionMode):
        self.path = path / f"{path.name}.mcap"
        self._file = self.path.open("xb")
        self._compression = "zstd" if compression == CompressionMode.STORAGE else ""
        self._offset = 0
        """Bytes handed to the file."""
        self._schemas: dict[str, Schema] = {}
        self._channels: dict[int, Channel] = {}
        """rosbags connection id -> its channel."""
        self._channel_ids: dict[int, int] = {}
        self._chunk = bytearray()
        """The records of the chunk in progress (uncompressed)."""
        self._index: dict[int, list[int]] = {}
        """channel id -> [log time, offset in the chunk, ...] of the chunk's messages (empty: none yet)."""
        self._chunk_times = (0, 0)
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = {}
        """channel id -> messages in the chunks written, in the order of each channel's first message."""
        self._messages = 0
        self._times = (0, 0)
        self._chunk_count = 0
        self._put(MCAP0_MAGIC + _record(Header("ros2", f"vs_metrics; {LIBRARY_IDENTIFIER}")))

    def add_msgtype(self, connection: Connection) -> None:
        encoding = "ros2idl" if connection.msgdef.format == MessageDefinitionFormat.IDL else "ros2msg"
        schema = Schema(len(self._schemas) + 1, connection.msgdef.data.encode(), encoding, connection.msgtype)
        self._schemas[connection.msgtype] = schema
        self._chunk += _record(schema)
        self._chunk_full()

    def add_connection(self, connection: Connection, offered_qos_profiles: str) -> None:
        channel = Channel(len(self._channels) + 1, connection.topic, connection.ext.serialization_format,
                          {"offered_qos_profiles": offered_qos_profiles}, self._schemas[connection.msgtype].id)
        self._channels[connection.id] = channel
        self._channel_ids[connection.id] = channel.id
        self._chunk += _record(channel)
        self._chunk_full()

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        self.write_many(timestamp, ((connection, data),))

    def write_many(self, timestamp: int, messages) -> None:
        """Messages [(Connection, CDR bytes), ...] logged and published at ``timestamp`` [ns], in order."""
        if not messages:
            return
        if not self._index:
            self._chunk_times = (timestamp, timestamp)
        else:
            start, end = self._chunk_times
            self._chunk_times = (min(start, timestamp), max(end, timestamp))
        if not self._messages:
            self._times = (timestamp, timestamp)
        else:
            start, end = self._times
            self._times = (min(start, timestamp), max(end, timestamp))
        self._messages += len(messages)
        chunk, index, channels, head = self._chunk, self._index, self._channel_ids, _MESSAGE_HEAD.pack
        for connection, data in messages:
            channel = channels[connection.id]
            entries = index.get(channel)
            if entries is None:
                index[channel] = entries = []
            entries += (timestamp, len(chunk))
            chunk += head(_MESSAGE, _MESSAGE_FIELDS + len(data), channel, 0, timestamp, timestamp)
            chunk += data
            if len(chunk) > CHUNK_BYTES:
                self._end_chunk()
                self._chunk_times = (timestamp, timestamp)

    def flush(self) -> None:
        """Close the chunk in progress and hand the file everything written so far."""
        self._end_chunk()
        self._file.flush()

    def close(self, version: int, metadata: str) -> None:
        """The rosbag2 metadata record, then the data end, the summary and the footer."""
        self._end_chunk()
        record = _record(Metadata("rosbag2", {"serialized_metadata": metadata}))
        self._metadata_indexes.append(MetadataIndex(self._offset, len(record), "rosbag2"))
        self._put(record + _record(DataEnd(0)))
        start, end = self._times
        statistics = Statistics(attachment_count=0, channel_count=len(self._channels),
                                channel_message_counts=self._counts, chunk_count=self._chunk_count,
                                message_count=self._messages, message_end_time=end, message_start_time=start,
                                metadata_count=len(self._metadata_indexes), schema_count=len(self._schemas))
        groups = [(Opcode.SCHEMA, self._schemas.values()), (Opcode.CHANNEL, self._channels.values()),
                  (Opcode.STATISTICS, (statistics,)), (Opcode.CHUNK_INDEX, self._chunk_indexes),
                  (Opcode.ATTACHMENT_INDEX, ()), (Opcode.METADATA_INDEX, self._metadata_indexes)]
        summary_start = self._offset
        summary = bytearray()
        offsets = []
        for opcode, records in groups:
            group = b"".join(_record(r) for r in records)
            offsets.append(SummaryOffset(opcode, summary_start + len(summary), len(group)))
            summary += group
        offsets_start = summary_start + len(summary)
        summary += b"".join(_record(o) for o in offsets)
        crc = zlib.crc32(_FOOTER_HEAD.pack(Opcode.FOOTER, 20, summary_start, offsets_start), zlib.crc32(summary))
        self._put(bytes(summary) + _record(Footer(summary_start, offsets_start, crc)) + MCAP0_MAGIC)
        self._file.close()

    def abort(self) -> None:
        self._file.close()

    def _put(self, data: bytes) -> None:
        self._file.write(data)
        self._offset += len(data)

    def _chunk_full(self) -> None:
        if len(self._chunk) > CHUNK_BYTES:
            self._end_chunk()

    def _end_chunk(self) -> None:
        """The chunk in progress (if it has messages) to the file, with its message indexes."""
        if not self._index:
            return
        self._chunk_count += 1
        data = bytes(self._chunk)
        if self._compression:
            import zstandard

            packed = zstandard.compress(data)
        else:
            packed = data
        start, end = self._chunk_times
        record = _record(Chunk(compression=self._compression, data=packed, message_end_time=end,
                               message_start_time=start, uncompressed_crc=zlib.crc32(data),
                               uncompressed_size=len(data)))
        indexes = bytearray()
        offsets = {}
        first = self._offset + len(record)
        counts = self._counts
        for channel, entries in self._index.items():
            counts[channel] = counts.get(channel, 0) + len(entries) // 2
            offsets[channel] = first + len(indexes)
            indexes += _INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 6 + 8 * len(entries), channel, 8 * len(entries))
            indexes += struct.pack(f"<{len(entries)}Q", *entries)
        self._chunk_indexes.append(ChunkIndex(chunk_length=len(record), chunk_start_offset=self._offset,
                                              compression=self._compression, compressed_size=len(packed),
                                              message_end_time=end, message_index_length=len(indexes),
                                              message_index_offsets=offsets, message_start_time=start,
                                              uncompressed_size=len(data)))
        self._put(record + indexes)
        self._chunk.clear()
        self._index.clear()


def _record(record) -> bytes:
    """The bytes of an ``mcap.records`` record."""
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


class _BagWriter(Writer):
    STORAGE_PLUGINS = {StoragePlugin.MCAP: McapStorage}

    def write_many(self, timestamp: int, messages: list) -> None:
        """``Writer.write`` of messages [(Connection, CDR bytes), ...] all stamped ``timestamp`` [ns], in
        one call to the storage (EpisodeBag's connections, no per-message compression)."""
        self.storage.write_many(timestamp, messages)
        counts = self.counts
        for connection, _ in messages:
            counts[connection.id] += 1
        if messages:
            self.min_timestamp = min(timestamp, self.min_timestamp)
            self.max_timestamp = max(timestamp, self.max_timestamp)


class EpisodeBag:
    """One episode's bag: ``write(topic, type, stamp_ns, cdr_bytes)``, ``end_measurement()`` after each
    measurement's messages (or ``write_measurement`` for both), then ``close()``.

    An existing bag of the same name (a rerun) is replaced; any other existing path is an error.
    """

    def __init__(self, path: Path | str):
        self.path = Path(path)
        if self.path.exists():
            if not _is_bag(self.path):
                raise FileExistsError(f"{self.path} exists and is not a bag; not overwriting it")
            shutil.rmtree(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = _BagWriter(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._connections = {}
        self.count = 0
        self.measurements = 0

    def write(self, topic: str, msgtype: str, stamp_ns: int, data: bytes) -> None:
        self._writer.write(self._connection(topic, msgtype), int(stamp_ns), data)
        self.count += 1

    def write_measurement(self, stamp_ns: int, messages: list[tuple[str, str, bytes]]) -> None:
        """A measurement's messages [(topic, type, CDR bytes), ...], all stamped ``stamp_ns``, in order;
        then ``end_measurement()``. The same bag as ``write`` of each and ``end_measurement()``."""
        connections = self._connections
        try:
            batch = [(connections[topic], data) for topic, _, data in messages]
        except KeyError:  # a topic's first message: its channel goes into the chunk just before it
            for topic, msgtype, data in messages:
                self.write(topic, msgtype, stamp_ns, data)
        else:
            self._writer.write_many(int(stamp_ns), batch)
            self.count += len(batch)
        self.end_measurement()

    def end_measurement(self) -> None:
        """A measurement's messages are written: every ``MEASUREMENTS_PER_CHUNK`` th goes to the file."""
        self.measurements += 1
        if self.measurements % MEASUREMENTS_PER_CHUNK == 0:
            self.flush()

    def flush(self) -> None:
        """What is written so far goes to the file as a chunk (it survives a kill of the process)."""
        self._writer.storage.flush()

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    @property
    def closed(self) -> bool:
        return self._writer is None

    def _connection(self, topic: str, msgtype: str) -> Connection:
        connection = self._connections.get(topic)
        if connection is None:
            msgdef, digest = _definition(msgtype)
            connection = self._writer.add_connection(topic, msgtype, msgdef=msgdef, rihs01=digest)
            self._connections[topic] = connection
        return connection


@functools.cache
def _definition(msgtype: str) -> tuple[str, str]:
    """The message definition and RIHS01 hash rosbags' ``add_connection`` takes from vs_graph.typestore."""
    typestore = project_typestore()
    return typestore.generate_msgdef(msgtype, ros_version=2)[0], typestore.hash_rihs01(msgtype)
