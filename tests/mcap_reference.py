"""The recorder before its records were packed by hand: mcap's own Writer as rosbags' MCAP storage
plugin, for tests/test_bag_writer.py (the same bytes) and benchmarks/bench_recorder.py (the cost)."""

from __future__ import annotations

from pathlib import Path

from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer as McapWriter
from rosbags.interfaces import Connection, MessageDefinitionFormat
from rosbags.rosbag2 import CompressionMode, StoragePlugin, Writer

from vs_graph.typestore import project_typestore


class McapWriterStorage:
    """``<bag>/<bag name>.mcap`` through mcap's Writer (its defaults: 1 MiB chunks, CRCs, every index),
    chunks compressed with zstd in rosbags' ``storage`` mode, else not."""

    def __init__(self, path: Path, compression: CompressionMode):
        self.path = path / f"{path.name}.mcap"
        self._file = self.path.open("xb")
        chunks = CompressionType.ZSTD if compression == CompressionMode.STORAGE else CompressionType.NONE
        self._mcap = McapWriter(self._file, compression=chunks)
        self._mcap.start(profile="ros2", library=f"vs_metrics; {LIBRARY_IDENTIFIER}")
        self._schemas: dict[str, int] = {}
        self._channels: dict[int, int] = {}

    def add_msgtype(self, connection: Connection) -> None:
        encoding = "ros2idl" if connection.msgdef.format == MessageDefinitionFormat.IDL else "ros2msg"
        self._schemas[connection.msgtype] = self._mcap.register_schema(connection.msgtype, encoding,
                                                                       connection.msgdef.data.encode())

    def add_connection(self, connection: Connection, offered_qos_profiles: str) -> None:
        self._channels[connection.id] = self._mcap.register_channel(
            connection.topic, connection.ext.serialization_format, self._schemas[connection.msgtype],
            {"offered_qos_profiles": offered_qos_profiles})

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        self._mcap.add_message(self._channels[connection.id], timestamp, bytes(data), timestamp)

    def flush(self) -> None:
        self._mcap.flush()

    def close(self, version: int, metadata: str) -> None:
        self._mcap.flush()
        self._mcap.add_metadata("rosbag2", {"serialized_metadata": metadata})
        self._mcap.finish()
        self._file.close()

    def abort(self) -> None:
        self._file.close()


class ReferenceWriter(Writer):
    """rosbags' Writer on ``McapWriterStorage``."""

    STORAGE_PLUGINS = {StoragePlugin.MCAP: McapWriterStorage}


class ReferenceBag:
    """``vs_metrics.bag.EpisodeBag``'s calls (``write``, ``end_measurement``, ``flush``, ``close``) on
    ``ReferenceWriter``, one rosbags ``write`` per message."""

    def __init__(self, path: Path | str, measurements_per_chunk: int):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = ReferenceWriter(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._connections = {}
        self._every = measurements_per_chunk
        self.measurements = 0

    def write(self, topic: str, msgtype: str, stamp_ns: int, data: bytes) -> None:
        connection = self._connections.get(topic)
        if connection is None:
            connection = self._connections[topic] = self._writer.add_connection(topic, msgtype,
                                                                                typestore=project_typestore())
        self._writer.write(connection, int(stamp_ns), data)

    def write_measurement(self, stamp_ns: int, messages) -> None:
        for topic, msgtype, data in messages:
            self.write(topic, msgtype, stamp_ns, data)
        self.end_measurement()

    def end_measurement(self) -> None:
        self.measurements += 1
        if self.measurements % self._every == 0:
            self.flush()

    def flush(self) -> None:
        self._writer.storage.flush()

    def close(self) -> None:
        self._writer.close()
