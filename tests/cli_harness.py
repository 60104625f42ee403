"""Running ``vs_orchestrator.cli.main`` in this process on paths built in a temporary working directory
(``world``), and checking that a command is refused as the CLI contract says (``assert_refused``)."""

from __future__ import annotations

import contextlib
import io
import os
import tempfile
import threading
from pathlib import Path

import yaml

from vs_orchestrator.cli import main

GUARD_S = 60.0
"""In-process guard against a hang (a FIFO opened, a scheduler waited for): far beyond any check's time."""
CONFIG = {"methods": ["ibvs"], "tasks": {"t1": [30]}, "noise_px": [0.0], "depth_modes": ["true"], "trials": 1}
QUICK = ["--no-report", "--no-ablations", "--no-progress", "--workers", "1"]
"""Sweep flags that keep a wrongly accepted path cheap (the test then fails on the exit code)."""


@contextlib.contextmanager
def world():
    """A temporary working directory holding one of each kind of thing a path can meet: a regular file
    ``f``, a directory ``d``, a FIFO, a loop of symbolic links, a dangling one, a valid sweep config
    ``cfg.yaml``, YAML files that are not gains files, and ``sweep/``, a sweep directory with a directory
    where its results.csv belongs."""
    with tempfile.TemporaryDirectory(prefix="vs-cli-paths-") as tmp, contextlib.chdir(tmp):
        root = Path(tmp).resolve()
        (root / "f").write_text("x\n")
        (root / "d").mkdir()
        os.mkfifo(root / "fifo")
        os.symlink("loop", root / "loop")
        os.symlink("nowhere", root / "dangling")
        (root / "cfg.yaml").write_text(yaml.safe_dump(CONFIG))
        (root / "other.yaml").write_text("colour: red\n")
        (root / "bad.yaml").write_text("methods: [ibvs\n")
        (root / "binary.yaml").write_bytes(b"\xff\xfe\x00gains")
        (root / "sweep").mkdir()
        (root / "sweep" / "config.yaml").write_text(yaml.safe_dump(CONFIG))
        (root / "sweep" / "results.csv").mkdir()
        yield root


def snapshot(root: Path) -> set:
    """Every entry under ``root``: its path, kind and, for files, content."""
    out = set()
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            content = p.read_bytes() if p.is_file() and not p.is_symlink() else None
            out.add((str(p.relative_to(root)), p.is_symlink(), p.is_dir(), content))
    return out


def run(argv: list[str]) -> tuple[int, str, str]:
    """``main(argv)`` in a thread of this process: its exit code, stdout and stderr. Fails when it is still
    running after GUARD_S; what it raised is raised here."""
    result: dict = {}
    out, err = io.StringIO(), io.StringIO()

    def target():
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                result["code"] = main(argv)
            except SystemExit as exc:
                result["code"] = exc.code
            except BaseException as exc:  # noqa: BLE001 - raised again in the test's thread
                result["raised"] = exc

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(GUARD_S)
    assert not thread.is_alive(), f"vs-orchestrate {' '.join(map(repr, argv))} still running after {GUARD_S:g} s"
    if "raised" in result:
        raise result["raised"]
    return result["code"], out.getvalue(), err.getvalue()


def assert_refused(argv: list[str], root: Path, names: str) -> str:
    """``argv``, run in ``root``, exits 2 with one line on stderr that contains ``names``, no traceback, and
    changes nothing under ``root``; returns that line."""
    before = snapshot(root)
    with contextlib.chdir(root):
        code, out, err = run(argv)
    assert code == 2, (argv, code, err)
    assert err.endswith("\n") and err.count("\n") == 1, err
    assert "Traceback" not in err and names in err, err
    assert out == ""
    assert snapshot(root) == before
    return err
