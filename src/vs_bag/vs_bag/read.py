"""Streaming reading of MCAP bags: rosbag2 directories, bare .mcap files, directories of bags.

A bag is read record by record, one chunk at a time, so memory does not grow with the bag. Message
definitions come from the bag's own schema records (a bag from a camera pipeline with other types,
or older versions of the project's types, still reads); a type without a definition in the bag falls
back to the ROS 2 Jazzy and the installed vs_interfaces definitions (vs_graph.typestore). Messages of
the topics a caller asks for are decoded chunk by chunk into columns (``vs_graph.cdr.Program``): each
chunk (or run of small chunks, about ``RUN_BYTES``) gives one ``Batch`` per topic.

A file cut short (a recorder killed with SIGKILL leaves no summary, no footer and no metadata.yaml)
is read up to its last intact record: every complete chunk is used, and ``FileStatus.problem`` says
where and how the file ends; a damaged one (a CRC, a size or a record that does not hold) is read up
to the last intact chunk before the damage. No length read off a file is allocated beyond
``MAX_RECORD_BYTES``. The top-level records are read here rather than with mcap's
``StreamReader``: that one turns every message index entry and every message into Python objects
(48 MB/s on the workbench's small messages), while here each chunk's message index locates its
messages with numpy; schema, channel and chunk records are parsed with mcap's record classes.

Anything that is not a readable bag raises ``BagError``: one line naming the file and the problem.
"""

from __future__ import annotations

import errno
import hashlib
import io
import os
import stat
import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Schema
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

from vs_graph.cdr import DecodeError, Program, Unsupported
from vs_graph.paths import file_kind
from vs_graph.typestore import project_typestore

MAGIC = b"\x89MCAP0\r\n"
NO_DEFINITION = "no definition in the bag, and neither a ROS 2 Jazzy nor a vs_interfaces type"
METADATA = "metadata.yaml"
IDL_SEPARATOR = "=" * 80 + "\n"
_HEAD = struct.Struct("<BQ")  # record opcode, payload length
_MESSAGE_HEAD = struct.Struct("<HIqq")  # channel id, sequence, log time, publish time (beyond 2**63: negative,
                                       # as the index's times become in int64)
_MESSAGE_HEAD_SIZE = _MESSAGE_HEAD.size
RUN_BYTES = 1 << 20
"""Chunks and messages written outside chunks are decoded in runs of about this size."""
MAX_RECORD_BYTES = 1 << 28
"""The largest record (a chunk, also uncompressed) read: a larger length in a file is damage, and
memory stays bounded whatever a damaged length says."""

DAMAGE = (McapError, struct.error, UnicodeDecodeError, OverflowError)
"""What a damaged record raises while it is parsed (OverflowError: a length beyond 2**63 that mcap's
record classes hand to a read)."""

_OTHER_FORMATS = {
    b"SQLite format 3\x00": "a rosbag2 SQLite3 bag (only MCAP storage is supported)",
    b"#ROSBAG V": "a ROS 1 bag (only ROS 2 MCAP bags are supported)",
}


class BagError(Exception):
    """A file or directory that is not a readable bag; the message names it and the problem."""

    def __init__(self, path: Path | str, problem: str):
        super().__init__(f"{path}: {problem}")
        self.path = Path(path)
        self.problem = problem


# --- what a bag is ------------------------------------------------------------------------------

@dataclass(frozen=True)
class Bag:
    """One bag: its MCAP files in recording order and its rosbag2 metadata (None when absent).

    ``path`` is the rosbag2 directory or the bare .mcap file; ``compression`` is rosbag2's
    compression mode: "" (none, or chunk compression inside the MCAP), "file" or "message".
    """

    path: Path
    files: tuple[Path, ...]
    metadata: dict | None = field(repr=False)
    compression: str = ""

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def size(self) -> int:
        return sum(f.stat().st_size for f in self.files if f.exists())

    def recorded_counts(self) -> dict[str, int] | None:
        """Message count per topic according to metadata.yaml (None without it)."""
        if self.metadata is None:
            return None
        out = {}
        for entry in self.metadata.get("topics_with_message_count") or []:
            meta = entry.get("topic_metadata") or {}
            if "name" in meta:
                out[meta["name"]] = int(entry.get("message_count", 0))
        return out


MAX_DEPTH = 32
"""Directory levels below a BAG argument that are searched for bags."""
MAX_METADATA_BYTES = 16 << 20
"""The largest metadata.yaml read."""
NO_BAGS = "no bags in this directory"


def find_bags(path: Path | str, errors: list[BagError] | None = None) -> list[Bag]:
    """The bags at ``path``: a rosbag2 directory, a bare .mcap file or a directory holding bags
    (searched recursively in sorted order, at most ``MAX_DEPTH`` levels). BagError when there is none
    or ``path`` is no bag.

    Symbolic links are followed, and every directory and file is taken once (by device and inode):
    a link back up the tree or to a bag found already adds nothing; real directories are searched
    before linked ones, so a bag reached both ways is named by its real path. Only regular files are
    opened: a FIFO, a device or a socket is refused by its type. With ``errors``, a bad bag inside a
    directory of bags is appended there and skipped, so one broken episode does not hide the others."""
    path = Path(path)
    st = _stat(path)
    if stat.S_ISREG(st.st_mode):
        if path.name == METADATA:
            return [_directory_bag(path.parent)]
        _check_magic(path)
        return [Bag(path, (path,), None)]
    if not stat.S_ISDIR(st.st_mode):
        raise BagError(path, f"{file_kind(st.st_mode)}, neither a bag file nor a directory")
    return _search(path, st, 0, set(), errors)


def _search(path: Path, st: os.stat_result, depth: int, seen: set, errors: list[BagError] | None) -> list[Bag]:
    """The bags of directory ``path`` (``seen``: (device, inode) of what was taken already)."""
    key = (st.st_dev, st.st_ino)
    if key in seen:
        return []
    seen.add(key)
    bag = _directory_bag(path, strict=False)
    if bag is not None:
        return [bag] if _take(seen, bag.files) else []
    if depth >= MAX_DEPTH:
        raise BagError(path, f"more than {MAX_DEPTH} directory levels below the argument: not searched")
    try:
        children = sorted(path.iterdir())
    except OSError as exc:
        raise BagError(path, f"cannot list the directory: {exc.strerror or exc}") from None
    bags: list[Bag] = []
    n_errors = len(errors or ())
    for child in sorted((c for c in children if not c.name.startswith(".")), key=lambda c: c.is_symlink()):
        try:
            cst = _stat(child)
            if stat.S_ISDIR(cst.st_mode):
                try:
                    bags.extend(_search(child, cst, depth + 1, seen, errors))
                except BagError as exc:
                    if exc.problem != NO_BAGS:
                        raise
            elif child.suffix == ".mcap":
                if not stat.S_ISREG(cst.st_mode):
                    raise BagError(child, f"{file_kind(cst.st_mode)}, not a bag file")
                if _take(seen, [child]):
                    bags.append(Bag(child, (child,), None))
        except BagError as exc:
            if errors is None:
                raise
            errors.append(exc)
    if not bags and len(errors or ()) == n_errors:
        raise BagError(path, NO_BAGS)
    return bags


def _take(seen: set, files) -> bool:
    """Marks ``files`` as taken; False when every one of them was taken already."""
    keys = set()
    for f in files:
        st = f.stat()
        keys.add((st.st_dev, st.st_ino))
    if keys <= seen:
        return False
    seen |= keys
    return True


def _stat(path: Path) -> os.stat_result:
    """``os.stat`` (links followed) or BagError naming what is wrong with the path."""
    try:
        return path.stat()
    except OSError as exc:
        problem = {errno.ENOENT: "no such file or directory", errno.ENOTDIR: "not a directory: a part of the path is a file",
                   errno.ELOOP: "a loop of symbolic links", errno.EACCES: "permission denied"}.get(exc.errno)
        if exc.errno == errno.ENOENT and path.is_symlink():
            problem = f"a symbolic link to {os.readlink(path)}, which does not exist"
        raise BagError(path, problem or f"cannot be read: {exc.strerror or exc}") from None


def _regular(path: Path, what: str = "not a bag file") -> os.stat_result:
    st = _stat(path)
    if not stat.S_ISREG(st.st_mode):
        raise BagError(path, f"{file_kind(st.st_mode)}, {what}")
    return st


def _directory_bag(path: Path, strict: bool = True) -> Bag | None:
    """A rosbag2 directory (metadata.yaml, or .mcap files only: a recording cut short)."""
    meta_path = path / METADATA
    try:
        entries = sorted(path.iterdir())
    except OSError as exc:
        raise BagError(path, f"cannot list the directory: {exc.strerror or exc}") from None
    mcaps = [p for p in entries if (p.suffix == ".mcap" or p.name.endswith(".mcap.zstd")) and not p.is_dir()]
    if meta_path not in entries:
        if not mcaps:
            if strict:
                raise BagError(path, f"no {METADATA} and no .mcap file: not a rosbag2 directory")
            return None
        for f in mcaps:
            _regular(f)
        return Bag(path, tuple(mcaps), None, "file" if mcaps[0].name.endswith(".zstd") else "")
    if _regular(meta_path, f"not a {METADATA} file").st_size > MAX_METADATA_BYTES:
        raise BagError(meta_path, f"larger than {MAX_METADATA_BYTES} bytes: not a rosbag2 metadata file")
    try:
        raw = yaml.safe_load(meta_path.read_text())
        info = raw["rosbag2_bagfile_information"]
    except (yaml.YAMLError, KeyError, TypeError, UnicodeDecodeError) as exc:
        raise BagError(meta_path, f"not a rosbag2 metadata file ({type(exc).__name__})") from None
    except OSError as exc:
        raise BagError(meta_path, f"cannot be read: {exc.strerror or exc}") from None
    _check_metadata(info, meta_path)
    storage = info.get("storage_identifier") or ""
    if storage != "mcap":
        raise BagError(path, f"storage {storage!r}: only MCAP bags are supported")
    mode = (info.get("compression_mode") or "").lower()
    if mode not in ("", "none", "file", "message"):
        raise BagError(path, f"unknown compression mode {mode!r}")
    if mode in ("file", "message") and (info.get("compression_format") or "zstd") != "zstd":
        raise BagError(path, f"compression format {info.get('compression_format')!r}: only zstd is supported")
    names = info.get("relative_file_paths") or [p.name for p in mcaps]
    files = tuple(path / n for n in names)
    missing = [f.name for f in files if not f.exists()]
    if missing:
        shown = (name if name.isprintable() else repr(name) for name in missing)  # one line, whatever the names
        raise BagError(path, f"{METADATA} lists {', '.join(shown)}, which does not exist")
    for f in files:
        _regular(f)
    return Bag(path, files, info, "" if mode == "none" else mode)


def _check_metadata(info, meta_path: Path) -> None:
    """BagError unless the fields of rosbag2_bagfile_information that are read have their types."""
    def refuse(what: str):
        raise BagError(meta_path, f"not a rosbag2 metadata file: {what} (without it the .mcap files read alone)")

    if not isinstance(info, dict):
        refuse("no rosbag2_bagfile_information mapping")
    for name in ("storage_identifier", "compression_mode", "compression_format"):
        if not isinstance(info.get(name, ""), (str, type(None))):
            refuse(f"{name} is not a string")
    names = info.get("relative_file_paths") or []
    if not isinstance(names, list) or not all(isinstance(n, str) and n for n in names):
        refuse("relative_file_paths is not a list of file names")
    topics = info.get("topics_with_message_count") or []
    if not isinstance(topics, list):
        refuse("topics_with_message_count is not a list")
    for entry in topics:
        meta = entry.get("topic_metadata") if isinstance(entry, dict) else None
        count = entry.get("message_count", 0) if isinstance(entry, dict) else None
        if not (isinstance(meta, dict) and all(isinstance(meta.get(k, ""), str) for k in ("name", "type"))
                and isinstance(count, int) and not isinstance(count, bool) and count >= 0):
            refuse(f"topics_with_message_count has an entry {entry!r:.80}")


def _check_magic(path: Path) -> None:
    with path.open("rb") as fh:
        head = fh.read(len(MAGIC))
    if not head:
        raise BagError(path, "empty file (0 bytes), not a bag")
    if head != MAGIC:
        if path.name.endswith(".zstd") and head[:4] == b"\x28\xb5\x2f\xfd":
            return
        for magic, what in _OTHER_FORMATS.items():
            if head == magic[:len(MAGIC)]:
                raise BagError(path, what)
        raise BagError(path, "not an MCAP file (it does not start with the MCAP magic bytes)")


# --- what reading found -------------------------------------------------------------------------

@dataclass
class TopicStats:
    """Messages of one topic read so far: type, count, first and last log time [ns]."""

    topic: str
    msgtype: str
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None

    def add(self, count: int, first_ns: int, last_ns: int) -> None:
        self.count += count
        self.first_ns = first_ns if self.first_ns is None else min(self.first_ns, first_ns)
        self.last_ns = last_ns if self.last_ns is None else max(self.last_ns, last_ns)


@dataclass
class FileStatus:
    """How far one MCAP file could be read: ``complete`` when its footer was reached, else
    ``problem`` says where it ends (``intact_bytes`` of ``size`` bytes were usable)."""

    path: Path
    size: int
    complete: bool = False
    intact_bytes: int = 0
    chunks: int = 0
    messages: int = 0
    problem: str | None = None


class Columns(dict):
    """Decoded columns of one topic (field path -> array): a field that the bag's definition of the
    type lacks (another version of it, or damage) is a BagError naming the topic and the field."""

    def __init__(self, columns: dict, path: Path, topic: str, msgtype: str):
        super().__init__(columns)
        self._where = (path, topic, msgtype)

    def __missing__(self, name: str):
        path, topic, msgtype = self._where
        raise BagError(path, f"topic {topic} ({msgtype}): the bag's definition of the type has no field {name}")


@dataclass
class Batch:
    """Messages of one topic from one chunk, in log-time order: ``log_ns`` (n,) int64 and the
    decoded ``columns`` (field path -> array with leading axis n, see ``vs_graph.cdr``)."""

    topic: str
    msgtype: str
    log_ns: np.ndarray
    columns: dict[str, np.ndarray]

    def __len__(self) -> int:
        return int(self.log_ns.size)


ALL = frozenset({"*"})
"""A selection of every field of a topic."""

Selector = Callable[[str, str], "frozenset[str] | None"]
"""(topic, msgtype) -> the field paths to decode (``ALL``: every field), or None to only count the
topic's messages."""


@dataclass
class _Channel:
    id: int
    topic: str
    msgtype: str
    encoding: str
    schema: Schema | None
    fields: frozenset | None = None  # what to decode; None: count only
    program: Program | None = None
    stats: TopicStats | None = None


class BagReader:
    """Reads one bag's files in order; iterating yields, per chunk, the list of ``Batch`` es of the
    selected topics in it.

    After (or during) iteration: ``topics`` (topic -> TopicStats of every topic), ``files``
    (a FileStatus per file read so far), ``bytes_read`` (payload bytes read from the files).
    """

    def __init__(self, bag: Bag, select: Selector):
        self.bag = bag
        self.select = select
        self.topics: dict[str, TopicStats] = {}
        self.files: list[FileStatus] = []
        self.bytes_read = 0

    @property
    def complete(self) -> bool:
        return bool(self.files) and all(f.complete for f in self.files)

    @property
    def problems(self) -> list[str]:
        return [f"{f.path}: {f.problem}" for f in self.files if f.problem]

    def __iter__(self) -> Iterator[list[Batch]]:
        """The batches of each chunk (a list, one Batch per selected topic present in the chunk)."""
        for path in self.bag.files:
            yield from _FileReader(self, path).chunks()

    def declared_topics(self) -> dict[str, str]:
        """topic -> type of every topic the bag says it holds before it is read: metadata.yaml's
        list, else the channels of each MCAP file's summary (an intact, uncompressed file); empty
        when neither is there (a file cut short)."""
        out: dict[str, str] = {}
        for entry in (self.bag.metadata or {}).get("topics_with_message_count") or []:
            meta = entry.get("topic_metadata") or {}
            if meta.get("name") and meta.get("type"):
                out[meta["name"]] = _normalise_type(meta["type"])
        if out or self.bag.compression == "file":
            return out
        for path in self.bag.files:
            try:
                out.update(_summary_topics(path))
            except (OSError, *DAMAGE):
                continue
        return out

    def channel_topic(self, topic: str, msgtype: str) -> TopicStats:
        stats = self.topics.get(topic)
        if stats is None:
            stats = self.topics[topic] = TopicStats(topic, msgtype)
        return stats


class _Truncated(Exception):
    def __init__(self, offset: int, what: str):
        super().__init__(what)
        self.offset = offset
        self.what = what


class _FileReader:
    def __init__(self, bag_reader: BagReader, path: Path):
        self.r = bag_reader
        self.path = path
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, _Channel] = {}
        self.status = FileStatus(path, path.stat().st_size)
        bag_reader.files.append(self.status)
        self.message_compressed = bag_reader.bag.compression == "message"
        self._run: list[tuple[bytes, list[bytes] | None]] = []  # decompressed chunks with their message
        self._loose = bytearray()  # index records, and runs of message records written outside chunks
        self._run_bytes = 0

    # --- records ----------------------------------------------------------------------------------

    def _open(self):
        fh = self.path.open("rb")
        if self.r.bag.compression == "file" or self.path.name.endswith(".zstd"):
            import zstandard

            return fh, _ZstdStream(zstandard.ZstdDecompressor().stream_reader(fh, read_across_frames=True)), None
        return fh, fh, self.status.size

    def _records(self, stream, size: int | None) -> Iterator[tuple[int, bytes]]:
        """(opcode, payload) of the records of interest; stops after the footer.

        Raises _Truncated where the file stops making sense."""
        head = _read_exact(stream, len(MAGIC))
        if not head:
            raise BagError(self.path, "empty file (0 bytes), not a bag")
        if head != MAGIC:
            raise BagError(self.path, "not an MCAP file (it does not start with the MCAP magic bytes)")
        pos = len(MAGIC)
        wanted = (Opcode.CHUNK, Opcode.MESSAGE_INDEX, Opcode.MESSAGE, Opcode.SCHEMA, Opcode.CHANNEL, Opcode.FOOTER)
        while True:
            self.status.intact_bytes = pos
            head = _read_exact(stream, _HEAD.size)
            if len(head) < _HEAD.size:
                raise _Truncated(pos, "ends without the MCAP footer" if not head else "ends inside a record header")
            op, length = _HEAD.unpack(head)
            if size is not None and length > size - pos - _HEAD.size:
                raise _Truncated(pos, f"ends inside a {_opcode_name(op)} record ({size - pos - _HEAD.size} of its "
                                      f"{length} bytes present)")
            if op in wanted:
                if length > MAX_RECORD_BYTES:
                    raise McapError(f"a {_opcode_name(op)} record of {length} bytes declared, more than the "
                                    f"{MAX_RECORD_BYTES} this reader takes")
                payload = _read_exact(stream, length)
                if len(payload) < length:
                    raise _Truncated(pos, f"ends inside a {_opcode_name(op)} record ({len(payload)} of its {length} "
                                          "bytes present)")
            else:
                payload = b""
                _skip(stream, length)
            pos += _HEAD.size + length
            yield op, payload
            if op == Opcode.FOOTER:
                self.status.intact_bytes = pos
                tail = _read_exact(stream, len(MAGIC))
                if tail != MAGIC:
                    raise _Truncated(pos, "ends without the closing MCAP magic bytes")
                self.status.intact_bytes = pos + len(MAGIC)
                self.status.complete = True
                return

    def chunks(self) -> Iterator[list[Batch]]:
        """The batches of each run of chunks (and of messages written outside chunks).

        A chunk is taken once the message index records that follow it are read: they give the
        offset of every message in the chunk, so the records need not be walked one by one. Small
        chunks (a recorder that flushes every few measurements) are decoded together, in runs of
        about ``RUN_BYTES``."""
        fh, stream, size = self._open()
        chunk: bytes | None = None
        index: list[bytes] = []
        cut: _Truncated | None = None
        damage: Exception | None = None
        try:
            try:
                for op, payload in self._records(stream, size):
                    if op == Opcode.MESSAGE_INDEX:
                        index.append(payload)
                        continue
                    if chunk is not None:
                        self._chunk(chunk, index)
                        chunk, index = None, []
                    if self._run_bytes >= RUN_BYTES or op in (Opcode.SCHEMA, Opcode.CHANNEL):
                        yield from self._drain()  # (a top-level channel may need a schema of the run)
                    if op == Opcode.CHUNK:
                        self._close_loose()
                        chunk = payload
                    elif op == Opcode.MESSAGE:
                        self._loose += _HEAD.pack(op, len(payload)) + payload
                        self._run_bytes += _HEAD.size + len(payload)
                    elif op == Opcode.SCHEMA:
                        self._schema(payload)
                    elif op == Opcode.CHANNEL:
                        self._channel(payload)
                if chunk is not None:
                    self._chunk(chunk, index)
            except _Truncated as exc:
                cut = exc
                if chunk is not None:  # complete, only (some of) its index is missing
                    self._chunk(chunk, index)
            yield from self._drain()
        except DAMAGE as exc:
            damage = exc
            try:  # the intact chunks before the damage
                yield from self._drain()
            except DAMAGE:
                pass
        except OSError as exc:
            raise BagError(self.path, f"cannot read: {exc.strerror or exc}") from None
        finally:
            fh.close()
        st = self.status
        read = f"{st.chunks} intact chunk(s), {st.messages} messages"
        if damage is not None:
            st.complete = False
            st.problem = (f"damaged after byte {st.intact_bytes} of {st.size}: {str(damage) or type(damage).__name__}; "
                          f"read up to there ({read})")
        elif cut is not None:
            st.problem = f"cut short: {cut.what}; read up to byte {st.intact_bytes} of {st.size} ({read}); no summary"

    # --- runs of chunks ---------------------------------------------------------------------------

    def _close_loose(self) -> None:
        """Messages written outside chunks so far become a segment of the run."""
        if self._loose:
            self._run.append((bytes(self._loose), None))
            self._loose = bytearray()

    def _drain(self) -> Iterator[list[Batch]]:
        """The batches of the run gathered so far, its segments decoded as one buffer."""
        self._close_loose()
        run, self._run, self._run_bytes = self._run, [], 0
        if not run:
            return
        data = run[0][0] if len(run) == 1 else b"".join(d for d, _ in run)
        yield from self._messages(data, _locate(run, np.frombuffer(data, dtype=np.uint8)))

    def _chunk(self, payload: bytes, index: list[bytes]) -> None:
        """A complete chunk record (and its message index records) joins the run."""
        chunk = Chunk.read(ReadDataStream(io.BytesIO(payload)))
        if chunk.uncompressed_size > MAX_RECORD_BYTES:
            raise McapError(f"a chunk of {chunk.uncompressed_size} bytes (uncompressed) declared, more than the "
                            f"{MAX_RECORD_BYTES} this reader takes")
        data = _decompress(chunk.compression, chunk.data, chunk.uncompressed_size)
        if len(data) != chunk.uncompressed_size:
            raise McapError(f"chunk of {len(data)} bytes, {chunk.uncompressed_size} declared")
        if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
            raise McapError("chunk CRC mismatch")
        self.status.chunks += 1
        self.r.bytes_read += len(payload)
        self._run.append((data, index))
        self._run_bytes += len(data)

    def _messages(self, data: bytes, located: tuple[np.ndarray, ...]) -> Iterator[list[Batch]]:
        """The batches of the selected topics in ``data`` (records of chunks and top-level messages).

        ``located``: offsets, channel ids, record lengths and log times of the messages that the
        chunks' message index records list (``_locate``); whatever they do not cover (schema and
        channel records, messages of an index cut off) is walked record by record."""
        offsets, cid_arr, len_arr, time_arr = located
        start_arr = offsets + _HEAD.size + _MESSAGE_HEAD_SIZE
        len_arr = len_arr - _MESSAGE_HEAD_SIZE
        ends = start_arr + len_arr
        gaps_from = np.r_[0, ends]
        gaps_to = np.r_[offsets, len(data)]
        cids: list[int] = []
        starts: list[int] = []
        lengths: list[int] = []
        times: list[int] = []
        for lo, hi in zip(gaps_from[gaps_from < gaps_to].tolist(), gaps_to[gaps_from < gaps_to].tolist()):
            self._walk(data, lo, hi, cids, starts, lengths, times)
        if cids:
            cid_arr = np.r_[cid_arr, np.array(cids, dtype=np.int64)]
            start_arr = np.r_[start_arr, np.array(starts, dtype=np.int64)]
            len_arr = np.r_[len_arr, np.array(lengths, dtype=np.int64)]
            time_arr = np.r_[time_arr, np.array(times, dtype=np.int64)]
            order = np.argsort(start_arr, kind="stable")
            cid_arr, start_arr, len_arr, time_arr = cid_arr[order], start_arr[order], len_arr[order], time_arr[order]
        if not cid_arr.size:
            return
        self.status.messages += cid_arr.size
        batches: list[Batch] = []
        order = np.argsort(cid_arr, kind="stable")
        bounds = np.flatnonzero(np.diff(cid_arr[order])) + 1
        for sel in np.split(order, bounds):
            cid = int(cid_arr[sel[0]])
            ch = self.channels.get(cid)
            if ch is None:
                raise McapError(f"message on channel {cid}, which no channel record defines")
            t = time_arr[sel]
            ch.stats.add(int(sel.size), int(t.min()), int(t.max()))
            if ch.fields is None:
                continue
            buf, s, n = data, start_arr[sel], len_arr[sel]
            if self.message_compressed:
                buf, s, n = _decompress_messages(data, s, n)
            try:
                columns = Columns(ch.program.decode(buf, s, n, ch.fields), self.path, ch.topic, ch.msgtype)
            except (DecodeError, Unsupported) as exc:
                raise BagError(self.path, f"topic {ch.topic} ({ch.msgtype}): cannot decode: {exc}") from None
            batches.append(Batch(ch.topic, ch.msgtype, t, columns))
        if batches:
            yield batches

    def _walk(self, data: bytes, pos: int, end: int, cids: list, starts: list, lengths: list, times: list) -> None:
        """Records of ``data[pos:end]`` one by one: register schemas and channels, list messages."""
        unpack_head, unpack_msg = _HEAD.unpack_from, _MESSAGE_HEAD.unpack_from
        while pos < end:
            if end - pos < _HEAD.size:
                raise McapError("chunk ends inside a record header")
            op, length = unpack_head(data, pos)
            body = pos + _HEAD.size
            if body + length > end:
                raise McapError("chunk ends inside a record")
            if op == Opcode.MESSAGE:
                if length < _MESSAGE_HEAD_SIZE:
                    raise McapError("message record shorter than its header")
                cid, _, log_time, _ = unpack_msg(data, body)
                cids.append(cid)
                starts.append(body + _MESSAGE_HEAD_SIZE)
                lengths.append(length - _MESSAGE_HEAD_SIZE)
                times.append(log_time)
            elif op == Opcode.SCHEMA:
                self._schema(data[body:body + length])
            elif op == Opcode.CHANNEL:
                self._channel(data[body:body + length])
            pos = body + length

    # --- schemas and channels ---------------------------------------------------------------------

    def _schema(self, payload: bytes) -> None:
        schema = Schema.read(ReadDataStream(io.BytesIO(payload)))
        self.schemas[schema.id] = schema

    def _channel(self, payload: bytes) -> None:
        rec = Channel.read(ReadDataStream(io.BytesIO(payload)))
        if rec.id in self.channels:
            return
        schema = self.schemas.get(rec.schema_id)
        msgtype = schema.name if schema is not None else _type_from_metadata(self.r.bag, rec.topic) or "?"
        msgtype = _normalise_type(msgtype)
        if not (schema is not None and schema.data) and msgtype not in project_typestore().fielddefs:
            raise BagError(self.path, f"topic {rec.topic}: unknown message type {msgtype} ({NO_DEFINITION})")
        ch = _Channel(rec.id, rec.topic, msgtype, rec.message_encoding, schema)
        ch.stats = self.r.channel_topic(rec.topic, msgtype)
        ch.fields = self.r.select(rec.topic, msgtype)
        if ch.fields is not None:
            if rec.message_encoding != "cdr":
                raise BagError(self.path, f"topic {rec.topic}: message encoding {rec.message_encoding!r}, "
                                          "only cdr is supported")
            ch.program = program_for(msgtype, schema, self.path, rec.topic)
        self.channels[rec.id] = ch


def _type_from_metadata(bag: Bag, topic: str) -> str | None:
    for entry in (bag.metadata or {}).get("topics_with_message_count") or []:
        meta = entry.get("topic_metadata") or {}
        if meta.get("name") == topic:
            return meta.get("type")
    return None


def _normalise_type(name: str) -> str:
    """'pkg/Type' -> 'pkg/msg/Type' (rosbags' and rosidl's full names)."""
    parts = name.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return name


# --- message definitions ------------------------------------------------------------------------

_PROGRAMS: dict[tuple, Program] = {}


def program_for(msgtype: str, schema: Schema | None, path: Path, topic: str) -> Program:
    """The decoder of ``msgtype`` from its schema (cached by the definition's text)."""
    data = schema.data if schema is not None else b""
    key = (msgtype, schema.encoding if schema is not None else "", hashlib.sha1(data).hexdigest())
    program = _PROGRAMS.get(key)
    if program is not None:
        return program
    types: dict = {}
    if data:
        try:
            text = data.decode()
            if schema.encoding == "ros2msg":
                types = get_types_from_msg(text, msgtype)
            elif schema.encoding == "ros2idl":
                types = {}
                if text.startswith(IDL_SEPARATOR + "IDL: "):
                    for part in text.split(IDL_SEPARATOR)[1:]:
                        types.update(get_types_from_idl(part.split("\n", 1)[1]))
                else:
                    types = get_types_from_idl(text)
            else:
                raise BagError(path, f"topic {topic}: schema encoding {schema.encoding!r} of {msgtype} is not "
                                     "ros2msg or ros2idl")
        except BagError:
            raise
        except Exception as exc:  # rosbags' parsers raise their own error types
            raise BagError(path, f"topic {topic}: the bag's definition of {msgtype} does not parse: {exc}") from None
    fielddefs = dict(project_typestore().fielddefs)
    fielddefs.update(types)
    if msgtype not in fielddefs:
        raise BagError(path, f"topic {topic}: unknown message type {msgtype} ({NO_DEFINITION})")
    deserialize = _fallback_deserializer(msgtype, types)
    try:
        program = Program(msgtype, fielddefs, deserialize)
    except Unsupported as exc:
        raise BagError(path, f"topic {topic}: unknown message type: {exc}") from None
    _PROGRAMS[key] = program
    return program


def _fallback_deserializer(msgtype: str, types: dict):
    """bytes -> message of rosbags' per-message deserialiser, with the bag's own definitions ``types``
    (which may be other versions of the project's: a Jazzy typestore of their own, built on first use)
    or else the project's."""
    state: dict = {}

    def deserialize(raw: bytes):
        store = state.get("store")
        if store is None:
            if types:
                store = get_typestore(Stores.ROS2_JAZZY)
                store.register(types)
            else:
                store = project_typestore()
            state["store"] = store
        return store.deserialize_cdr(raw, msgtype)

    return deserialize


# --- helpers ------------------------------------------------------------------------------------

_FOOTER = struct.Struct("<BQQQI")  # opcode, length (20), summary start, summary offset start, summary CRC


def _summary_topics(path: Path) -> dict[str, str]:
    """topic -> type of the channel records in an MCAP file's summary section ({} without one)."""
    size = path.stat().st_size
    tail = _FOOTER.size + len(MAGIC)
    if size < len(MAGIC) + tail:
        return {}
    with path.open("rb") as fh:
        fh.seek(size - tail)
        end = fh.read(tail)
        if end[-len(MAGIC):] != MAGIC:
            return {}
        op, length, start, _, _ = _FOOTER.unpack(end[:_FOOTER.size])
        if op != Opcode.FOOTER or length != 20 or not 0 < start < size - tail:
            return {}
        fh.seek(start)
        data = fh.read(size - tail - start)
    schemas: dict[int, str] = {}
    topics: dict[str, str] = {}
    pos = 0
    while pos + _HEAD.size <= len(data):
        op, length = _HEAD.unpack_from(data, pos)
        body = data[pos + _HEAD.size:pos + _HEAD.size + length]
        if op == Opcode.SCHEMA:
            schema = Schema.read(ReadDataStream(io.BytesIO(body)))
            schemas[schema.id] = schema.name
        elif op == Opcode.CHANNEL:
            channel = Channel.read(ReadDataStream(io.BytesIO(body)))
            topics[channel.topic] = _normalise_type(schemas.get(channel.schema_id, "?"))
        pos += _HEAD.size + length
    return topics


_NOT_LOCATED = tuple(np.zeros(0, dtype=np.int64) for _ in range(4))


def _locate(run: list[tuple[bytes, list[bytes] | None]], raw: np.ndarray) -> tuple[np.ndarray, ...]:
    """Offsets in ``raw`` (the run's segments one after the other; sorted), channel ids, record
    lengths and log times of the message records that the chunks' message index records list and
    that really are there; empty when an index does not match its chunk (the run is walked then)."""
    offs, times, cids, counts, bases, sizes = [], [], [], [], [], []
    base = 0
    for data, index in run:
        for payload in index or ():
            if len(payload) < 6:
                return _NOT_LOCATED
            cid, n_bytes = struct.unpack_from("<HI", payload, 0)
            if n_bytes % 16 or 6 + n_bytes > len(payload):
                return _NOT_LOCATED
            entries = np.frombuffer(payload, dtype="<u8", count=n_bytes // 8, offset=6)
            times.append(entries[0::2])
            offs.append(entries[1::2])
            cids.append(cid)
            counts.append(n_bytes // 16)
            bases.append(base)
            sizes.append(len(data))
        base += len(data)
    if not offs or not sum(counts):
        return _NOT_LOCATED
    head = _HEAD.size + _MESSAGE_HEAD_SIZE
    relative = np.concatenate(offs).astype(np.int64)  # beyond 2**63: negative
    if ((relative < 0) | (relative > np.repeat(np.array(sizes, np.int64) - head, counts))).any():
        return _NOT_LOCATED  # not inside its own chunk
    offsets = relative + np.repeat(np.array(bases, np.int64), counts)
    order = np.argsort(offsets, kind="stable")
    offsets = offsets[order]
    cid_arr = np.repeat(np.array(cids, np.int64), counts)[order]
    time_arr = np.concatenate(times).astype(np.int64)[order]
    lengths = _gather(raw, offsets + 1, "<u8")
    ok = ((raw[offsets] == Opcode.MESSAGE) & (lengths >= _MESSAGE_HEAD_SIZE)
          & (lengths <= (raw.size - _HEAD.size - offsets).astype(np.uint64))
          & (_gather(raw, offsets + _HEAD.size, "<u2").astype(np.int64) == cid_arr))
    if not ok.all():
        return _NOT_LOCATED
    lengths = lengths.astype(np.int64)
    ends = offsets + _HEAD.size + lengths
    if (ends[:-1] > offsets[1:]).any():
        return _NOT_LOCATED
    return offsets, cid_arr, lengths, time_arr


def _gather(raw: np.ndarray, at: np.ndarray, dtype: str) -> np.ndarray:
    """Values of ``dtype`` at byte offsets ``at`` of ``raw``."""
    dt = np.dtype(dtype)
    if at.size == 0:
        return np.zeros(0, dtype=dt)
    return np.ascontiguousarray(raw[at[:, None] + np.arange(dt.itemsize)]).view(dt)[:, 0]


def _read_exact(stream, n: int) -> bytes:
    if n == 0:
        return b""
    data = stream.read(n)
    if len(data) == n or not data:
        return data
    parts = [data]
    got = len(data)
    while got < n:
        more = stream.read(n - got)
        if not more:
            break
        parts.append(more)
        got += len(more)
    return b"".join(parts)


def _skip(stream, n: int) -> None:
    try:
        if stream.seekable():
            stream.seek(n, os.SEEK_CUR)
            return
    except (AttributeError, OSError):
        pass
    while n > 0:
        step = stream.read(min(n, 1 << 20))
        if not step:
            return
        n -= len(step)


class _ZstdStream:
    """A zstd-compressed file read as a stream: corrupt data raises McapError (damage), not ZstdError."""

    def __init__(self, reader):
        self._reader = reader

    def read(self, n: int) -> bytes:
        import zstandard

        try:
            return self._reader.read(n)
        except zstandard.ZstdError as exc:
            raise McapError(f"zstd data does not decompress: {exc}") from None

    def seekable(self) -> bool:
        return False


def _opcode_name(op: int) -> str:
    try:
        return Opcode(op).name.lower().replace("_", " ")
    except ValueError:
        return f"unknown (opcode {op:#x})"


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    """A chunk's records, decompressed; McapError when they do not come out as ``size`` bytes."""
    if compression == "":
        return data
    if compression == "zstd":
        return _unzstd(data, size)
    if compression == "lz4":
        import lz4.frame

        d = lz4.frame.LZ4FrameDecompressor()
        try:
            out = d.decompress(data, max_length=size)
        except RuntimeError as exc:
            raise McapError(f"lz4 chunk does not decompress: {exc}") from None
        if not d.eof:
            raise McapError(f"lz4 chunk does not end within its declared {size} bytes")
        return out
    raise McapError(f"unsupported chunk compression {compression!r}")


def _unzstd(data: bytes, limit: int) -> bytes:
    """zstd-compressed ``data`` decompressed, at most ``limit`` bytes; McapError for a frame that does
    not decompress or says or gives more (nothing larger than ``limit`` is allocated)."""
    import zstandard

    try:
        size = zstandard.frame_content_size(data)
        if size > limit:
            raise McapError(f"zstd frame of {size} bytes, more than the {limit} expected")
        if size >= 0:
            return zstandard.ZstdDecompressor().decompress(data)
        reader = zstandard.ZstdDecompressor().stream_reader(io.BytesIO(data), read_across_frames=True)
        parts, total = [], 0
        while part := reader.read(min(1 << 20, limit + 1 - total) or 1):
            parts.append(part)
            total += len(part)
            if total > limit:
                raise McapError(f"zstd data of more than the {limit} bytes expected")
        return b"".join(parts)
    except zstandard.ZstdError as exc:
        raise McapError(f"zstd data does not decompress: {exc}") from None


def _decompress_messages(data: bytes, starts: np.ndarray, lengths: np.ndarray):
    """rosbag2 per-message zstd compression: the decompressed messages packed into one buffer."""
    parts = [_unzstd(data[s:s + n], MAX_RECORD_BYTES) for s, n in zip(starts.tolist(), lengths.tolist())]
    sizes = np.array([len(p) for p in parts], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    return b"".join(parts), offsets, sizes
