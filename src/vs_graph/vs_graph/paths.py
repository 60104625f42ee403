"""Output paths checked before anything is written: what stops a directory or a file from being
written, as one phrase for the one line that a node or a command prints (``"<path>: <problem>"``).

A directory is made (with its parents) and a temporary file is created in it and removed, so the
answer is the file system's own (permissions, read-only mounts, /proc, a path under a regular file),
also for root, whom mode bits do not stop.
"""

from __future__ import annotations

import stat
import tempfile
from pathlib import Path


def directory_problem(path: Path | str) -> str | None:
    """None when files can be created in directory ``path`` (made if missing), else what stops it."""
    if not str(path):
        return "is empty: name a directory"
    path = Path(path)
    if path.exists() and not path.is_dir():
        return "exists and is not a directory"
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        return os_error(exc)
    return None


def output_file_problem(path: Path | str) -> str | None:
    """None when ``path`` can be written as a regular file (replaced if it exists; its directory made
    if missing), else what stops it: a directory, a FIFO, a device or a socket there, or a directory
    that cannot be made or written."""
    if not str(path):
        return "is empty: name a file"
    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        st = None
    except OSError as exc:
        return os_error(exc)
    if st is not None and not stat.S_ISREG(st.st_mode):
        return f"exists and is {file_kind(st.st_mode)}, not a regular file"
    problem = directory_problem(path.parent)
    return None if problem is None else f"its directory {path.parent} {problem}"


def file_kind(mode: int) -> str:
    """What an ``st_mode`` is, in words: 'a regular file', 'a directory', 'a FIFO', 'a character device', ..."""
    for test, what in ((stat.S_ISREG, "a regular file"), (stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket"), (stat.S_ISLNK, "a symbolic link")):
        if test(mode):
            return what
    return "a special file"


def os_error(exc: OSError) -> str:
    """An OSError of writing as the phrase of this module: ``cannot be written: <reason> (<file>)``."""
    where = f" ({exc.filename})" if exc.filename else ""
    return f"cannot be written: {exc.strerror or exc}{where}"
