"""The message definitions of the workbench for rosbags: ROS 2 Jazzy's types and the project's own.

The project's messages are registered from their installed .msg text (rosidl's), so the type hashes
are rosidl's and a bag written with this store is decoded from the bag alone by any reader (rosbags,
mcap + mcap-ros2-support, rosbag2). Used by the metrics node's bags, the bag reader (for a type the
bag does not define) and the tests' bag writer.
"""

from __future__ import annotations

import functools
from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

INTERFACE_PACKAGE = "vs_interfaces"


@functools.cache
def project_typestore():
    """rosbags' ROS 2 Jazzy typestore with every message of vs_interfaces registered (built once and
    shared: register nothing else into it)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for path in sorted((Path(get_package_share_directory(INTERFACE_PACKAGE)) / "msg").glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"{INTERFACE_PACKAGE}/msg/{path.stem}"))
    store.register(types)
    return store
