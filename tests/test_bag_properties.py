"""vs-bag on what users and broken recorders give it, in process (``vs_bag.cli.main``, no rclpy):

- command lines with generated paths (symbolic-link loops, FIFOs, sockets, devices, directories,
  paths under a regular file, /proc) and generated numbers: a bad one exits 2 with one line on
  stderr naming it, never a traceback, never an internal error (3), never a hang;
- bags damaged in generated ways (cut at any offset, bytes flipped, a region zeroed), written by the
  metrics node's recorder (small chunks, CRCs) and by rosbags (one large chunk, no CRCs): they read
  up to where the damage begins with a warning naming the file (exit 4), or are refused with one line
  naming the bag (exit 2); a cut file reads exactly the messages of the chunks before the cut. Each
  run has a time limit and an address-space limit, so an allocation sized from a damaged length
  fails the test instead of the machine.

Regression tests of the filed defects are here too (issue 11, items 4, 7 and 9).
"""
from __future__ import annotations

import contextlib
import math
import os
import resource
import shutil
import signal
import socket
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from bagsynth import measurements_of, record_like_the_metrics_node, write_stream
from vs_bag import cli as bag_cli
from vs_bag.read import BagReader, find_bags
from vs_core.halt import MAX_ITERATIONS, MAX_STEADY_ITERATIONS

pytestmark = pytest.mark.unit

TIME_LIMIT_S = 20
MEMORY_HEADROOM = 1 << 30
"""Address space a run may add to the test process's (a damaged length must not be allocated)."""
PROPERTY = settings(max_examples=25, suppress_health_check=[HealthCheck.function_scoped_fixture])
"""Fewer examples than the profile's 50: the unit tier's time budget (each example runs a command)."""


@contextlib.contextmanager
def bounded(seconds: float = TIME_LIMIT_S):
    """A time limit (SIGALRM interrupts even a blocking open()) and an address-space limit."""
    def late(signum, frame):
        raise TimeoutError(f"more than {seconds} s")

    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    used = int(Path("/proc/self/statm").read_text().split()[0]) * resource.getpagesize()
    previous = signal.signal(signal.SIGALRM, late)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    resource.setrlimit(resource.RLIMIT_AS, (used + MEMORY_HEADROOM, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def run(capsys, *argv) -> tuple[int, str, str]:
    with bounded():
        code = bag_cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err and "internal error" not in err, err
    return code, out, err


def one_error_line(err: str, command: str, names: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"vs-bag {command}: error: ") and names in lines[0], (names, lines[0])
    return lines[0]


@pytest.fixture(scope="module")
def zoo(tmp_path_factory) -> dict[str, Path]:
    """A directory of things that are not bags, and two small bags."""
    root = tmp_path_factory.mktemp("zoo")
    z = {"root": root}
    z["bag"] = root / "bags" / "good"
    z["bag"].parent.mkdir()
    write_stream(z["bag"], episodes=1, steps=12)
    z["file"] = root / "notes.txt"
    z["file"].write_text("not a bag\n")
    z["mcap_text"] = root / "notes.mcap"
    z["mcap_text"].write_text("not a bag either\n")
    z["fifo"] = root / "fifo"
    os.mkfifo(z["fifo"])
    z["fifo_mcap"] = root / "fifo.mcap"
    os.mkfifo(z["fifo_mcap"])
    z["fifo_csv"] = root / "fifo.csv"
    os.mkfifo(z["fifo_csv"])
    z["dir_csv"] = root / "dir.csv"
    z["dir_csv"].mkdir()
    z["empty_dir"] = root / "empty"
    z["empty_dir"].mkdir()
    z["loop"] = root / "loop"
    z["loop"].mkdir()
    (z["loop"] / "self").symlink_to(".")
    z["loops"] = root / "loops"
    z["loops"].mkdir()
    for name in ("a", "b", "c"):
        (z["loops"] / name).symlink_to(".")
    z["dangling"] = root / "dangling"
    z["dangling"].symlink_to(root / "nowhere")
    z["ring"] = root / "ring_a"
    z["ring"].symlink_to(root / "ring_b")
    (root / "ring_b").symlink_to(z["ring"])
    z["deep"] = root / "deep"
    (z["deep"] / Path(*["d"] * 40)).mkdir(parents=True)
    z["socket"] = root / "sock"
    server = socket.socket(socket.AF_UNIX)
    server.bind(str(z["socket"]))
    server.close()
    z["fifo_bag"] = root / "fifo_bag"  # a rosbag2 directory whose .mcap is a FIFO
    z["fifo_bag"].mkdir()
    os.mkfifo(z["fifo_bag"] / "fifo_bag_0.mcap")
    z["fifo_meta"] = root / "fifo_meta"  # ... whose metadata.yaml is a FIFO
    z["fifo_meta"].mkdir()
    os.mkfifo(z["fifo_meta"] / "metadata.yaml")
    return z


BAD_BAGS = {  # path -> what the one line says
    "file": "not an MCAP file", "mcap_text": "not an MCAP file", "fifo": "a FIFO", "fifo_mcap": "a FIFO",
    "dir_csv": "no bags in this directory", "empty_dir": "no bags in this directory",
    "loop": "no bags in this directory", "loops": "no bags in this directory", "dangling": "which does not exist",
    "ring": "a loop of symbolic links", "deep": "more than 32 directory levels", "socket": "a socket",
    "fifo_bag": "a FIFO", "fifo_meta": "a FIFO", "/dev/null": "a character device", "/dev/zero": "a character device",
    "file/x": "a part of the path is a file", "/dev/null/x": "a part of the path is a file",
    "/proc/self/no_such_bag": "no such file or directory", "missing": "no such file or directory",
}


def zoo_path(z: dict, key: str) -> Path:
    if key.startswith("/"):
        return Path(key)
    head, _, tail = key.partition("/")
    return z[head] / tail if tail else z.get(head, z["root"] / head)


def out_args(command: str, z: dict) -> list:
    root = z["root"]
    return {"export": ["--out", root / "out" / "steps.parquet"], "plot": ["--out", root / "figs"]}.get(command, [])


# --- generated command lines ----------------------------------------------------------------------

@PROPERTY
@given(command=st.sampled_from(["info", "metrics", "export", "plot"]), key=st.sampled_from(sorted(BAD_BAGS)))
def test_a_path_that_is_no_bag_exits_2_with_one_line_naming_it(zoo, capsys, command, key):
    path = zoo_path(zoo, key)
    code, _, err = run(capsys, command, path, *out_args(command, zoo))
    assert code == 2
    assert BAD_BAGS[key] in one_error_line(err, command, str(path))


@PROPERTY
@given(parts=st.lists(st.sampled_from(["loop", "self", "loops", "a", "b", "bags", "good", "notes.txt", "fifo",
                                       ".", "deep", "d", "ring_a", "metadata.yaml", "x"]), min_size=1, max_size=8))
def test_any_path_through_the_zoo_lists_each_real_bag_once_or_exits_2(zoo, capsys, parts):
    """Paths made of links, loops, files and FIFOs: the bags found are each real file once (by
    device and inode), and anything else is refused in one line per problem, never a hang."""
    path = zoo["root"].joinpath(*parts)
    errors = []
    with bounded():
        try:
            bags = find_bags(path, errors)
        except Exception as exc:  # noqa: BLE001 - only BagError is allowed
            assert type(exc).__name__ == "BagError", repr(exc)
            bags = []
    files = [f.resolve() for b in bags for f in b.files]
    assert len(files) == len({(f.stat().st_dev, f.stat().st_ino) for f in files})
    code, _, err = run(capsys, "info", path)
    assert code in (0, 2)
    if code == 2:
        assert err and all(line.startswith("vs-bag info: error: ") for line in err.strip().splitlines()), err


BAD_OUTS = {
    "export": {"dir_csv": "exists and is a directory", "fifo_csv": "exists and is a FIFO", "file/x.csv": "cannot be written: Not a directory",
               "/proc/vs_bag_test/steps.csv": "its directory /proc/vs_bag_test cannot be written",
               "/proc/self/steps.csv": "cannot be written", "/dev/null": "must end in .parquet or .csv",
               "notes.txt": "must end in .parquet or .csv", "/dev/null/x.csv": "cannot be written: Not a directory"},
    "plot": {"file": "exists and is not a directory", "fifo": "exists and is not a directory",
             "file/figs": "cannot be written", "/proc/vs_bag_test": "cannot be written", "/dev/null": "exists and is not",
             "/dev/zero/figs": "cannot be written"},
}


@PROPERTY
@given(data=st.data())
def test_an_output_that_cannot_be_written_exits_2_before_reading(zoo, capsys, data):
    command = data.draw(st.sampled_from(sorted(BAD_OUTS)))
    key = data.draw(st.sampled_from(sorted(BAD_OUTS[command])))
    out = zoo_path(zoo, key)
    code, stdout, err = run(capsys, command, zoo["bag"], "--out", out)
    assert code == 2 and stdout == ""
    assert BAD_OUTS[command][key] in one_error_line(err, command, f"--out {out}")


NUMERIC = {  # option -> (kind, valid)
    "--steady-iterations": (int, lambda v: 1 <= v <= MAX_STEADY_ITERATIONS),
    "--max-iterations": (int, lambda v: 1 <= v <= MAX_ITERATIONS),
    "--success-px": (float, lambda v: math.isfinite(v) and v > 0),
    "--steady-px": (float, lambda v: math.isfinite(v) and v > 0),
    "--retreat-m": (float, lambda v: math.isfinite(v) and v > 0),
    "--fov-px": (float, lambda v: math.isfinite(v) and v > 0),
}
NUMBERS = {int: st.one_of(st.integers(-2**70, 2**70), st.integers(-3, MAX_STEADY_ITERATIONS + 3)),
           float: st.floats(allow_nan=True, allow_infinity=True)}


@settings(PROPERTY, max_examples=20)
@given(data=st.data())
def test_a_halt_criterion_out_of_its_range_exits_2_naming_the_option(zoo, capsys, data):
    option = data.draw(st.sampled_from(sorted(NUMERIC)))
    kind, valid = NUMERIC[option]
    value = data.draw(NUMBERS[kind])
    code, _, err = run(capsys, "metrics", zoo["bag"], option, repr(value))
    if valid(value):
        assert code in (0, 1), err  # 1: the episode ends elsewhere under these criteria
    else:
        assert code == 2
        one_error_line(err, "metrics", option)


def _not_an_int(text: str) -> bool:
    try:
        int(text)
    except ValueError:
        return True
    return False


@PROPERTY
@given(command=st.sampled_from(["metrics", "plot"]), text=st.text(max_size=12).filter(_not_an_int))
def test_a_count_that_does_not_parse_exits_2_in_one_line(zoo, capsys, command, text):
    option = {"metrics": "--steady-iterations", "plot": "--episode"}[command]
    code, _, err = run(capsys, command, zoo["bag"], *out_args(command, zoo), option, text)
    assert code == 2
    one_error_line(err, command, option)


@PROPERTY
@given(value=st.one_of(st.text(max_size=12), st.floats(max_value=-1e-300), st.just(math.nan), st.just(math.inf)))
def test_a_replay_tolerance_that_is_no_finite_number_at_least_0_exits_2(zoo, capsys, value):
    """Checked before the controller (and rclpy) is loaded."""
    text = value if isinstance(value, str) else repr(value)
    try:
        if math.isfinite(float(text)) and float(text) >= 0:
            return  # a valid tolerance: replay itself is the node tier's
    except ValueError:
        pass
    code, _, err = run(capsys, "replay", zoo["bag"], "--tolerance", text)
    assert code == 2
    one_error_line(err, "replay", "--tolerance")


# --- damaged bags ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def intact(tmp_path_factory) -> dict[str, tuple[bytes, dict]]:
    """The .mcap bytes of a bag of the recorder (small chunks, CRCs) and of rosbags (one chunk), with
    the (start, end, message count) of each of their chunks (mcap's own reader as the oracle)."""
    from mcap.reader import make_reader
    from mcap.records import Chunk, Message
    from mcap.stream_reader import StreamReader, breakup_chunk
    import pyarrow as pa

    pa.array([0])  # Arrow's memory pool reserves its address space now, before any limit
    root = tmp_path_factory.mktemp("intact")
    write_stream(root / "rosbags", episodes=2, steps=24)
    record_like_the_metrics_node(measurements_of(root / "rosbags"), root / "recorder")
    out = {}
    for name in ("recorder", "rosbags"):
        mcap = next((root / name).glob("*.mcap"))
        with mcap.open("rb") as fh:
            indexes = make_reader(fh).get_summary().chunk_indexes
            fh.seek(0)
            counts = [sum(isinstance(r, Message) for r in breakup_chunk(c))
                      for c in StreamReader(fh, emit_chunks=True).records if isinstance(c, Chunk)]
        chunks = [(ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length, n) for ci, n in zip(indexes, counts)]
        out[name] = (mcap.read_bytes(), {"chunks": chunks, "metadata": (root / name / "metadata.yaml").read_text(),
                                         "name": mcap.name})
    assert len(out["recorder"][1]["chunks"]) > 5 and len(out["rosbags"][1]["chunks"]) == 1
    return out


def damaged_bag(tmp: Path, data: bytes, about: dict, with_metadata: bool = True) -> Path:
    """A rosbag2 directory of the (damaged) ``data`` under ``tmp``: its .mcap and, if asked for, the
    metadata.yaml of the intact bag."""
    bag = tmp / "damaged"
    shutil.rmtree(bag, ignore_errors=True)
    bag.mkdir(parents=True)
    (bag / about["name"]).write_bytes(data)
    if with_metadata:
        (bag / "metadata.yaml").write_text(about["metadata"])
    return bag


def check_damaged(capsys, bag: Path, command: str = "metrics") -> int:
    code, out, err = run(capsys, command, bag, *(["--out", bag.parent / "t.csv"] if command == "export" else []))
    assert code in (0, 1, 2, 4), (code, err)
    if code == 2:
        lines = [line for line in err.splitlines() if ": error: " in line]
        assert len(lines) == 1 and str(bag) in lines[0], err
    if code == 4:
        assert any(line.startswith(f"vs-bag {command}: ") and str(bag) in line for line in err.splitlines()), err
    return code


@settings(PROPERTY, max_examples=20)
@given(which=st.sampled_from(["recorder", "rosbags"]), where=st.floats(0, 1), with_metadata=st.booleans())
def test_a_bag_cut_anywhere_reads_the_chunks_before_the_cut(intact, tmp_path_factory, capsys, which, where,
                                                           with_metadata):
    data, about = intact[which]
    cut = int(where * len(data))
    bag = damaged_bag(tmp_path_factory.mktemp("cut"), data[:cut], about, with_metadata)
    expected = sum(n for _, end, n in about["chunks"] if end <= cut)
    if cut < 8:  # not even the magic bytes: not an MCAP file
        code = check_damaged(capsys, bag, "info")
        assert code == 2
        return
    reader = BagReader(find_bags(bag)[0], lambda topic, msgtype: None)
    with bounded():
        for _ in reader:
            pass
    assert sum(t.count for t in reader.topics.values()) == expected
    assert reader.complete == (cut == len(data))
    code = check_damaged(capsys, bag, "info")
    assert code == (0 if cut == len(data) and with_metadata else 4 if expected else 2)


@settings(PROPERTY, max_examples=20)
@given(which=st.sampled_from(["recorder", "rosbags"]), command=st.sampled_from(["info", "metrics", "export"]),
       flips=st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(1, 255)), min_size=1, max_size=4),
       zero=st.one_of(st.none(), st.tuples(st.floats(0, 1, exclude_max=True), st.integers(1, 4096))))
def test_flipped_or_zeroed_bytes_read_a_prefix_or_are_refused_in_one_line(intact, tmp_path_factory, capsys, which,
                                                                        command, flips, zero):
    data, about = intact[which]
    damaged = bytearray(data)
    for where, mask in flips:
        damaged[int(where * len(data))] ^= mask
    if zero is not None:
        start = int(zero[0] * len(data))
        damaged[start:start + zero[1]] = bytes(len(damaged[start:start + zero[1]]))
    bag = damaged_bag(tmp_path_factory.mktemp("flip"), bytes(damaged), about)
    check_damaged(capsys, bag, command)


@pytest.mark.parametrize("length", [2**40, 2**63 + 5, 2**64 - 1])
def test_a_damaged_length_allocates_nothing_of_its_size(intact, tmp_path, capsys, length):
    """A chunk record's length, its declared uncompressed size and the length of its records set to
    more than the machine has: read up to there, without the allocation (the address-space limit would
    fail it), and no OverflowError (mcap's record classes hand a length beyond 2**63 to a read)."""
    import struct

    data, about = intact["recorder"]
    for start, _, _ in about["chunks"][:2]:
        for offset in (start + 1, start + 9 + 16, start + 9 + 32):  # record length, uncompressed size, records
            damaged = bytearray(data)
            damaged[offset:offset + 8] = struct.pack("<Q", length % 2**64)
            assert check_damaged(capsys, damaged_bag(tmp_path, bytes(damaged), about, False), "info") in (2, 4)


# --- regressions of the filed defects (issue 11) ----------------------------------------------------

def test_a_symlink_loop_lists_each_bag_once(zoo, tmp_path, capsys):
    """``self -> .`` listed the one bag 41 times (and export would have had its rows 41 times)."""
    sweep = tmp_path / "sweep"
    shutil.copytree(zoo["bag"], sweep / "good")
    (sweep / "self").symlink_to(".")
    (sweep / "good" / "again").symlink_to("..")
    assert [b.path for b in find_bags(sweep)] == [sweep / "good"]
    code, out, err = run(capsys, "info", "--json", sweep)
    assert code == 0 and out.count('"bag":') == 1, err


def test_two_symlink_loops_end_at_once(zoo, capsys):
    """Two links back to their directory made the walk take minutes (every path of up to 40 links)."""
    t0 = time.monotonic()
    code, _, err = run(capsys, "info", zoo["loops"])
    assert code == 2 and "no bags in this directory" in err
    assert time.monotonic() - t0 < 5  # a bound for a hang, not a rate: the walk visits 4 entries


@pytest.mark.parametrize("key", ["fifo", "/dev/null", "/dev/zero"])
def test_a_fifo_or_a_device_as_the_bag_exits_2_without_opening_it(zoo, capsys, key):
    """A FIFO blocked in open() (or /dev/zero was read to a MemoryError), exit 3: refused by type now."""
    path = zoo_path(zoo, key)
    code, _, err = run(capsys, "info", path)
    assert code == 2 and ("a FIFO" if key == "fifo" else "a character device") in one_error_line(err, "info", str(path))


def test_a_huge_steady_iterations_exits_2_before_allocating(zoo, capsys):
    """--steady-iterations 1000000000000 allocated the tracker's window (MemoryError, exit 3)."""
    code, _, err = run(capsys, "metrics", "--steady-iterations", 10**12, zoo["bag"])
    assert code == 2 and f"1..{MAX_STEADY_ITERATIONS}" in one_error_line(err, "metrics", "--steady-iterations")


@pytest.mark.parametrize("command, key", [("plot", "file"), ("plot", "file/figs"), ("export", "dir_csv"),
                                          ("export", "file/x.csv"), ("export", "fifo_csv")])
def test_plot_and_export_to_an_output_that_cannot_be_written_exit_2(zoo, capsys, command, key):
    """An output naming a directory, a FIFO or a path under a file exited 3."""
    code, _, err = run(capsys, command, zoo["bag"], "--out", zoo_path(zoo, key))
    assert code == 2
    one_error_line(err, command, f"--out {zoo_path(zoo, key)}")


def test_a_sweep_with_one_damaged_bag_reads_the_others_and_names_it(intact, zoo, tmp_path, capsys):
    """A sweep directory with a bag cut short (as SIGKILL leaves it) and one with a 0-byte .mcap:
    the good bag reads in full, the cut one up to its cut (exit 4), the empty one is named (exit 2)."""
    data, about = intact["recorder"]
    sweep = tmp_path / "sweep"
    shutil.copytree(zoo["bag"], sweep / "a_good")
    (sweep / "b_cut").mkdir()
    (sweep / "b_cut" / "b_cut_0.mcap").write_bytes(data[:len(data) // 2])
    code, out, err = run(capsys, "info", "--json", sweep)
    assert code == 4 and out.count('"bag":') == 2
    assert "incomplete:" in err and str(sweep / "b_cut" / "b_cut_0.mcap") in err and "a_good" not in err
    (sweep / "c_empty").mkdir()
    (sweep / "c_empty" / "c_empty_0.mcap").write_bytes(b"")
    code, out, err = run(capsys, "info", "--json", sweep)
    assert code == 2 and out.count('"bag":') == 2
    assert [line for line in err.splitlines() if ": error: " in line] == \
        [f"vs-bag info: error: {sweep / 'c_empty'}: nothing to read: empty file (0 bytes), not a bag"] or \
        "c_empty" in err


def test_a_log_time_beyond_2_63_is_read_not_an_internal_error(tmp_path, capsys):
    """MCAP log times are uint64; one past 2**63 (a damaged or foreign stamp) on a message that is
    walked rather than indexed (no chunks here) overflowed int64 (exit 3)."""
    from mcap.writer import Writer

    from vs_graph.typestore import project_typestore

    path = tmp_path / "late.mcap"
    with path.open("wb") as fh:
        w = Writer(fh, use_chunking=False)
        w.start(profile="ros2", library="test")
        text, _ = project_typestore().generate_msgdef("std_msgs/msg/String", ros_version=2)
        schema = w.register_schema("std_msgs/msg/String", "ros2msg", text.encode())
        channel = w.register_channel("/note", "cdr", schema)
        for stamp in (2**64 - 1, 5):
            w.add_message(channel, stamp, b"\x00\x01\x00\x00\x02\x00\x00\x00x\x00", stamp)
        w.finish()
    code, out, err = run(capsys, "info", "--json", path)
    assert code == 0 and '"count": 2' in out, err


def test_a_camera_pose_that_is_no_rotation_stops_the_recomputation_there(zoo, tmp_path, capsys):
    """A zero quaternion in camera_pose (a foreign bag, or damage) raised ValueError out of metrics
    (exit 3); now the episode cannot be checked from that measurement on (exit 1)."""
    groups = measurements_of(zoo["bag"])
    for group in groups[3:]:
        for i, (topic, msgtype, stamp, data) in enumerate(group):
            if topic == "/camera_pose":
                group[i] = (topic, msgtype, stamp, data[:-32] + bytes(32))  # orientation x, y, z, w = 0
    record_like_the_metrics_node(groups, tmp_path / "zero_pose")
    code, out, err = run(capsys, "metrics", tmp_path / "zero_pose")
    assert code == 1 and "cannot check: measurement 3: camera_pose: quaternion (0.0, 0.0, 0.0, 0.0) is zero" in out, \
        out + err


def test_a_definition_without_a_field_the_tools_need_is_refused_naming_it(zoo, tmp_path, capsys):
    """camera_pose under a definition of PoseStamped whose field is named otherwise (another version,
    or a flipped byte in the schema) raised KeyError out of metrics (exit 3); now the bag is refused
    in one line naming the topic and the field."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    target = tmp_path / "renamed.mcap"
    with next(zoo["bag"].glob("*.mcap")).open("rb") as src, target.open("wb") as out:
        w = Writer(out)
        w.start(profile="ros2", library="test")
        schemas, channels = {}, {}
        for schema, channel, message in make_reader(src).iter_messages(log_time_order=False):
            if schema.id not in schemas:
                text = schema.data.replace(b"Point position", b"Point pnsition")
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, text)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(channel.topic, channel.message_encoding, schemas[schema.id])
            w.add_message(channels[channel.id], message.log_time, message.data, message.publish_time)
        w.finish()
    code, _, err = run(capsys, "metrics", target)
    assert code == 2
    one_error_line(err, "metrics", f"{target}: topic /camera_pose (geometry_msgs/msg/PoseStamped): the bag's "
                                   "definition of the type has no field pose.position.x")


def test_a_corrupt_zstd_compressed_file_reads_up_to_the_corruption(intact, tmp_path, capsys):
    """rosbag2's file compression (.mcap.zstd) with a flipped byte raised ZstdError (exit 3)."""
    import zstandard

    data, _ = intact["rosbags"]
    packed = bytearray(zstandard.ZstdCompressor(level=1, write_checksum=True).compress(data))
    packed[len(packed) // 2] ^= 0x55
    path = tmp_path / "bag.mcap.zstd"
    path.write_bytes(bytes(packed))
    code, _, err = run(capsys, "info", path)
    assert code in (2, 4) and str(path) in err and "zstd data does not decompress" in err, err


JUNK = st.one_of(st.none(), st.booleans(), st.integers(-2**70, 2**70), st.floats(), st.text(max_size=8),
                 st.lists(st.integers(), max_size=2), st.dictionaries(st.text(max_size=4), st.integers(), max_size=2),
                 st.just([{"topic_metadata": {"name": [], "type": 3}, "message_count": "many"}]))


@settings(PROPERTY, max_examples=20)
@given(data=st.data())
def test_a_metadata_yaml_with_values_of_the_wrong_type_is_refused_naming_it(zoo, tmp_path_factory, capsys, data):
    """A value of metadata.yaml replaced by one of another type raised AttributeError or TypeError
    (exit 3); now the bag reads (the value was not needed) or metadata.yaml is refused in one line."""
    import yaml

    meta = yaml.safe_load((zoo["bag"] / "metadata.yaml").read_text())
    node, key = meta["rosbag2_bagfile_information"], None
    while True:  # walk down to a value to replace
        keys = list(node) if isinstance(node, dict) else list(range(len(node)))
        if not keys:
            break
        key = data.draw(st.sampled_from(keys))
        if not isinstance(node[key], (dict, list)) or data.draw(st.booleans()):
            break
        node = node[key]
    if key is None:
        return
    node[key] = data.draw(JUNK)
    bag = tmp_path_factory.mktemp("meta") / "bag"
    shutil.copytree(zoo["bag"], bag)
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta))
    code, _, err = run(capsys, "metrics", bag)
    assert code in (0, 1, 2, 4), err
    if code == 2:
        one_error_line(err, "metrics", str(bag))


@pytest.mark.parametrize("name", ["\r", "a\nb.mcap", "\x1b[2J.mcap"])
def test_a_missing_file_named_with_control_characters_is_refused_in_one_line(zoo, tmp_path, capsys, name):
    """metadata.yaml listing a file whose name holds a line break broke the refusal over two lines
    (found by the property above); such a name is shown quoted."""
    import yaml

    bag = tmp_path / "bag"
    shutil.copytree(zoo["bag"], bag)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())
    meta["rosbag2_bagfile_information"]["relative_file_paths"] = [name]
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta))
    code, _, err = run(capsys, "metrics", bag)
    assert code == 2
    assert repr(name) in one_error_line(err, "metrics", str(bag))
