"""Episode bags in rosbag2 layout (a directory with metadata.yaml and one .mcap file).

Written with rosbags (bag version 9, MCAP storage) and the definitions of vs_graph.typestore, so
every reader (rosbags, mcap + mcap-ros2-support, rosbag2) decodes them from the bag alone. The
payloads are the CDR bytes rclpy serialises. A bag is closed when its episode halts: metadata.yaml and the MCAP
footer are written then, so a finished episode's bag survives a later kill of the node.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

from rosbags.rosbag2 import StoragePlugin, Writer

from vs_graph.typestore import project_typestore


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


class EpisodeBag:
    """One episode's bag: ``write(topic, type, stamp_ns, cdr_bytes)``, then ``close()``.

    An existing bag of the same name (a rerun) is replaced; any other existing path is an error.
    """

    def __init__(self, path: Path | str):
        self.path = Path(path)
        if self.path.exists():
            if not _is_bag(self.path):
                raise FileExistsError(f"{self.path} exists and is not a bag; not overwriting it")
            shutil.rmtree(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._connections = {}
        self.count = 0

    def write(self, topic: str, msgtype: str, stamp_ns: int, data: bytes) -> None:
        connection = self._connections.get(topic)
        if connection is None:
            connection = self._writer.add_connection(topic, msgtype, typestore=project_typestore())
            self._connections[topic] = connection
        self._writer.write(connection, int(stamp_ns), data)
        self.count += 1

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    @property
    def closed(self) -> bool:
        return self._writer is None
