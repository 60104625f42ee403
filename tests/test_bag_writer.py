"""The recorder's MCAP writer (vs_metrics.bag.McapStorage packs each message's records itself) writes
the bytes mcap's own Writer writes for the same calls (tests/mcap_reference.py, the recorder before):
the .mcap file at every flush (what a killed recorder leaves) and at the end, and metadata.yaml; and
mcap's and rosbags' readers give back every message with its stamp."""

from __future__ import annotations

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, StoragePlugin, Writer

from mcap_reference import ReferenceBag, ReferenceWriter
from vs_graph.typestore import project_typestore
from vs_metrics import bag as recorder
from vs_metrics.bag import MEASUREMENTS_PER_CHUNK, EpisodeBag, McapStorage

pytestmark = pytest.mark.unit

LATCHED = [("/episode", "vs_interfaces/msg/EpisodeInfo"), ("/goal_features", "vs_interfaces/msg/FeaturePoints"),
           ("/camera_info", "sensor_msgs/msg/CameraInfo")]
STEP = [("/clock", "rosgraph_msgs/msg/Clock"), ("/features", "vs_interfaces/msg/FeaturePoints"),
        ("/features_true", "vs_interfaces/msg/FeaturePoints"), ("/camera_pose", "geometry_msgs/msg/PoseStamped"),
        ("/scene_markers", "visualization_msgs/msg/MarkerArray"), ("/episode_progress", "vs_interfaces/msg/EpisodeProgress"),
        ("/cmd_twist", "geometry_msgs/msg/TwistStamped"), ("/status", "vs_interfaces/msg/ControllerStatus")]
RESULT = ("/episode_result", "vs_interfaces/msg/EpisodeResult")


def episode(seed: int, steps: int):
    """(latched [(topic, type, bytes)], [(stamp, [(topic, type, bytes), ...]) per measurement], result): random
    payloads (the writer never decodes them), some measurements without some streams (a missed measured
    feature message, no answer at the halt), one with a message of more than a chunk's bytes."""
    rng = np.random.default_rng(seed)

    def payload(size: int) -> bytes:
        return rng.integers(0, 256, size, dtype=np.uint8).tobytes()

    stamp0 = int(rng.integers(1, 2**40))
    latched = [(topic, msgtype, payload(int(rng.integers(0, 400)))) for topic, msgtype in LATCHED]
    big = int(rng.integers(1, steps))
    measurements = []
    for k in range(steps):
        kept = [s for s in STEP if rng.random() > 0.1 or s[0] != "/features"]
        if k == steps - 1:
            kept = kept[:-2]
        messages = [(topic, msgtype, payload(recorder.CHUNK_BYTES + 7 if k == big and topic == "/scene_markers"
                                             else int(rng.integers(0, 300)))) for topic, msgtype in kept]
        measurements.append((stamp0 + k * 31_250_000, messages))
    return stamp0, latched, measurements, (*RESULT, payload(200))


def record(bag, stamp0, latched, measurements, result, whole: bool, prefixes: list) -> None:
    """The metrics node's calls: latched messages and a flush, each measurement (``write_measurement`` or,
    ``whole`` False, ``write`` of each and ``end_measurement``), the result, ``close``; the .mcap file's
    bytes after every flush into ``prefixes``."""
    mcap = next(bag.path.glob("*.mcap"))
    for topic, msgtype, data in latched:
        bag.write(topic, msgtype, stamp0, data)
    bag.flush()
    prefixes.append(mcap.read_bytes())
    for k, (stamp, messages) in enumerate(measurements):
        if whole or k % 3:
            bag.write_measurement(stamp, messages)
        else:
            for topic, msgtype, data in messages:
                bag.write(topic, msgtype, stamp, data)
            bag.end_measurement()
        if bag.measurements % MEASUREMENTS_PER_CHUNK == 0:
            prefixes.append(mcap.read_bytes())
    bag.write(*result[:2], stamp0, result[2])  # a result stamped before the measurements (none observed)
    bag.close()


@pytest.mark.parametrize("seed, steps", [(0, 70), (1, 3), (2, 41)])
@pytest.mark.parametrize("whole", [True, False])
def test_the_recorder_writes_the_bytes_of_mcaps_writer(tmp_path, seed, steps, whole):
    ours, theirs = tmp_path / "ours" / "bag", tmp_path / "theirs" / "bag"  # one name: metadata.yaml holds it
    flushed_ours, flushed_theirs = [], []
    stamp0, latched, measurements, result = episode(seed, steps)
    record(EpisodeBag(ours), stamp0, latched, measurements, result, whole, flushed_ours)
    record(ReferenceBag(theirs, MEASUREMENTS_PER_CHUNK), stamp0, latched, measurements, result, whole, flushed_theirs)
    assert len(flushed_ours) == len(flushed_theirs) == 1 + steps // MEASUREMENTS_PER_CHUNK
    for k, (a, b) in enumerate(zip(flushed_ours, flushed_theirs)):
        assert a == b, f"the file after flush {k} differs"
    for name in ("bag.mcap", "metadata.yaml"):
        assert (ours / name).read_bytes() == (theirs / name).read_bytes(), name

    expected = sorted([(stamp0, t, d) for t, _, d in latched] + [(stamp0, result[0], result[2])]
                      + [(s, t, d) for s, messages in measurements for t, _, d in messages])
    with (ours / "bag.mcap").open("rb") as fh:
        read = [(m.log_time, c.topic, m.data) for _, c, m in make_reader(fh).iter_messages(log_time_order=True)]
    assert sorted(read) == expected
    with Reader(ours) as reader:
        assert reader.message_count == len(expected)
        read = [(stamp, c.topic, bytes(data)) for c, stamp, data in reader.messages()]
    assert sorted(read) == expected


def test_zstd_chunks_are_the_bytes_of_mcaps_writer(tmp_path):
    """In rosbags' ``storage`` compression mode the chunks are zstd-compressed, as mcap's Writer does."""

    class OurWriter(Writer):
        STORAGE_PLUGINS = {StoragePlugin.MCAP: McapStorage}

    stamp0, latched, measurements, result = episode(3, 20)
    ours, theirs = tmp_path / "ours" / "bag", tmp_path / "theirs" / "bag"
    for path, cls in ((ours, OurWriter), (theirs, ReferenceWriter)):
        path.parent.mkdir()
        writer = cls(path, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        writer.open()
        connections = {}
        for stamp, messages in [(stamp0, latched)] + measurements:
            for topic, msgtype, data in messages:
                if topic not in connections:
                    connections[topic] = writer.add_connection(topic, msgtype, typestore=project_typestore())
                writer.write(connections[topic], stamp, data)
            writer.storage.flush()
        writer.close()
    assert (ours / "bag.mcap").read_bytes() == (theirs / "bag.mcap").read_bytes()
    with (ours / "bag.mcap").open("rb") as fh:
        chunks = list(make_reader(fh).get_summary().chunk_indexes)
    assert chunks and all(c.compression == "zstd" for c in chunks)
