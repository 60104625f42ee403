"""Episode bags in rosbag2 layout (a directory with metadata.yaml and one .mcap file).

rosbags' Writer (bag version 9) writes metadata.yaml and the message definitions of vs_graph.typestore,
so every reader (rosbags, mcap + mcap-ros2-support, rosbag2) decodes a bag from the bag alone; the
MCAP file itself is written by mcap's Writer (``McapStorage``, a rosbags storage plugin), whose
``flush()`` closes the chunk in progress and writes it out. The payloads are the CDR bytes rclpy
serialises. A bag is flushed after the episode's description and then every
``MEASUREMENTS_PER_CHUNK`` measurements, so a recorder killed with SIGKILL leaves a file that reads up
to its last flushed measurement (no footer, no summary, no metadata.yaml: ``vs-bag`` reads it as cut
short). A bag is closed when its episode halts: metadata.yaml and the MCAP footer are written then,
so a finished episode's bag survives a later kill of the node.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer as McapWriter
from rosbags.interfaces import Connection, MessageDefinitionFormat
from rosbags.rosbag2 import CompressionMode, StoragePlugin, Writer

from vs_graph.typestore import project_typestore

MEASUREMENTS_PER_CHUNK = 8
"""Measurements per MCAP chunk: the most a recorder killed mid-episode loses (benchmarks/README.md,
"The recorder", for what a chunk costs)."""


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
    """rosbags' storage-plugin protocol (``rosbags.rosbag2.Writer.STORAGE_PLUGINS``) on mcap's Writer:
    ``<bag>/<bag name>.mcap``, chunks compressed with zstd in rosbags' ``storage`` mode, else not."""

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
        """Close the chunk in progress and hand the file everything written so far."""
        self._mcap.flush()

    def close(self, version: int, metadata: str) -> None:
        self._mcap.flush()
        self._mcap.add_metadata("rosbag2", {"serialized_metadata": metadata})
        self._mcap.finish()
        self._file.close()

    def abort(self) -> None:
        self._file.close()


class _BagWriter(Writer):
    STORAGE_PLUGINS = {StoragePlugin.MCAP: McapStorage}


class EpisodeBag:
    """One episode's bag: ``write(topic, type, stamp_ns, cdr_bytes)``, ``end_measurement()`` after each
    measurement's messages, then ``close()``.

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
        connection = self._connections.get(topic)
        if connection is None:
            connection = self._writer.add_connection(topic, msgtype, typestore=project_typestore())
            self._connections[topic] = connection
        self._writer.write(connection, int(stamp_ns), data)
        self.count += 1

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
