"""Path arguments checked before any work starts: each problem is a ``PathError`` of one line that names
the argument and the path (``vs-orchestrate`` exits 2 with it).

Inputs must exist, be of the right kind (a regular file, a directory) and be readable; a FIFO or a device
is never opened (``os.stat`` first), so a check never blocks. Outputs must be creatable and writable: the
nearest existing ancestor of a directory to create is a directory that takes a new entry (probed with a
temporary one, removed at once), and what already exists where the command writes a file or a directory is
of that kind. A check creates nothing.
"""

from __future__ import annotations

import errno
import os
import stat
import tempfile
from collections.abc import Iterable
from pathlib import Path

from vs_graph.paths import file_kind

_MISSING = (errno.ENOENT, errno.ENOTDIR)
_PROBE = ".vs-orchestrate-write-check-"


class PathError(ValueError):
    """A path argument that cannot serve: missing, of the wrong kind, unreadable or unwritable."""


def show(path: Path | str) -> str:
    """``path`` for a one-line message: as is when printable, else quoted with escapes (newlines, NUL)."""
    text = os.fspath(path)
    return text if text.isprintable() else repr(text)


class _Arg:
    """One path argument: its name (``--out``), the path as given, and its checks."""

    def __init__(self, name: str, path: Path | str):
        self.name, self.given = name, os.fspath(path)
        if self.given == "":
            raise PathError(f"{name}: empty path")
        if "\0" in self.given:
            raise PathError(f"{name} {show(self.given)}: contains a NUL byte")
        self.path = Path(self.given)

    def error(self, what: str) -> PathError:
        return PathError(f"{self.name} {show(self.given)}: {what}")

    def stat(self, path: Path) -> os.stat_result | None:
        """``os.stat(path)`` (following links), None when it does not exist; other failures (a loop of
        symbolic links, a name too long, no permission) are errors."""
        try:
            return os.stat(path)
        except OSError as exc:
            if exc.errno in _MISSING:
                return None
            raise self.error(self._strerror(path, exc)) from None

    def _strerror(self, path: Path, exc: OSError) -> str:
        where = "" if path == self.path else f"{show(path)}: "
        return f"{where}{(exc.strerror or str(exc)).lower()}"

    def existing_ancestor(self) -> tuple[Path, os.stat_result]:
        """The path itself or its nearest ancestor that exists, with its stat (a dangling symbolic link on
        the way is an error: what is written through it would land elsewhere)."""
        here = self.path
        while (st := self.stat(here)) is None:
            if os.path.islink(here):
                raise self.error(f"{show(here)} is a symbolic link to {show(os.readlink(here))}, which does not exist")
            if here.parent == here:
                raise self.error(f"{show(here)} does not exist")  # a working directory that was removed
            here = here.parent
        return here, st

    def not_a_directory(self, where: Path, st: os.stat_result) -> PathError:
        if where == self.path:
            return self.error(f"is {file_kind(st.st_mode)}, not a directory")
        return self.error(f"{show(where)} is {file_kind(st.st_mode)}, not a directory")

    def probe(self, where: Path, what: str) -> None:
        """Create and remove a temporary directory in ``where``: an error saying ``what`` cannot be done."""
        try:
            os.rmdir(tempfile.mkdtemp(prefix=_PROBE, dir=where))
        except OSError as exc:
            raise self.error(f"{what} ({(exc.strerror or str(exc)).lower()})") from None


def _existing(arg: _Arg) -> os.stat_result:
    """The stat of an input ``arg`` that exists; PathError naming what stands in its way otherwise."""
    where, st = arg.existing_ancestor()
    if where != arg.path:
        if not stat.S_ISDIR(st.st_mode):
            raise arg.not_a_directory(where, st)
        raise arg.error("does not exist")
    return st


def input_file(name: str, path: Path | str) -> Path:
    """``path``, a regular file that can be read."""
    arg = _Arg(name, path)
    st = _existing(arg)
    if not stat.S_ISREG(st.st_mode):
        raise arg.error(f"is {file_kind(st.st_mode)}, not a regular file")
    try:
        with open(arg.path, "rb"):
            pass
    except OSError as exc:
        raise arg.error(f"cannot be read ({(exc.strerror or str(exc)).lower()})") from None
    return arg.path


def input_dir(name: str, path: Path | str) -> Path:
    """``path``, a directory that can be listed."""
    arg = _Arg(name, path)
    st = _existing(arg)
    if not stat.S_ISDIR(st.st_mode):
        raise arg.not_a_directory(arg.path, st)
    if not os.access(arg.path, os.R_OK | os.X_OK):
        raise arg.error("cannot be read (permission denied)")
    return arg.path


def output_file(name: str, path: Path | str) -> Path:
    """``path``, a regular file to be (over)written: absent in an existing writable directory, or a regular
    file that can be written. Its directory is not created."""
    arg = _Arg(name, path)
    where, st = arg.existing_ancestor()
    if where == arg.path:
        if not stat.S_ISREG(st.st_mode):
            raise arg.error(f"is {file_kind(st.st_mode)}, not a regular file")
        try:
            with open(arg.path, "ab"):  # neither truncates nor changes it
                pass
        except OSError as exc:
            raise arg.error(f"cannot be written ({(exc.strerror or str(exc)).lower()})") from None
        return arg.path
    if not stat.S_ISDIR(st.st_mode):
        raise arg.not_a_directory(where, st)
    if where != arg.path.parent:
        raise arg.error(f"directory {show(arg.path.parent)} does not exist")
    arg.probe(where, f"cannot create a file in {show(where)}")
    return arg.path


def output_dir(name: str, path: Path | str, dirs: Iterable[str] = (), files: Iterable[str] = ()) -> Path:
    """``path``, a directory to write in: existing and writable, or creatable (with its parents). ``dirs``
    and ``files`` (relative paths) are what the command reads and writes under it: those that exist must be
    (writable) directories and regular files respectively."""
    arg = _Arg(name, path)
    where, st = arg.existing_ancestor()
    if not stat.S_ISDIR(st.st_mode):
        raise arg.not_a_directory(where, st)
    if where != arg.path:
        arg.probe(where, f"cannot create a directory in {show(where)}")
        return arg.path
    arg.probe(where, "cannot write in it")
    wanted = [(d, True) for d in dirs] + [(f, False) for f in files]
    for rel, is_dir in sorted(wanted, key=lambda w: len(Path(w[0]).parts)):
        child = arg.path / rel
        cst = arg.stat(child)
        if cst is None:
            continue
        if is_dir and not stat.S_ISDIR(cst.st_mode):
            raise arg.error(f"{show(child)} is {file_kind(cst.st_mode)}, where a directory belongs")
        if not is_dir and not stat.S_ISREG(cst.st_mode):
            raise arg.error(f"{show(child)} is {file_kind(cst.st_mode)}, where a regular file belongs")
        if not os.access(child, os.W_OK | (os.X_OK if is_dir else 0)):
            raise arg.error(f"{show(child)} cannot be written (permission denied)")
    return arg.path
