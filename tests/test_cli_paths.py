"""vs-orchestrate's path arguments: whatever cannot serve is refused before any work starts, in one line
naming the argument, exit 2, without blocking, and nothing is written (issue 11, item 4; --scheduler:
tests/test_cli_scheduler.py).

The properties run ``vs_orchestrator.cli.main`` in this process on paths built in a temporary
directory (which is also the working directory): regular files, directories, paths under a file, empty,
names longer than NAME_MAX, NUL bytes, loops and dangling symbolic links, FIFOs, devices, /proc and /sys.
"""

from __future__ import annotations

import os
import shutil

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from vs_core import gains
from vs_orchestrator import paths
from vs_orchestrator.cli import _stored_gains

from cli_harness import QUICK, assert_refused, world

pytestmark = pytest.mark.unit

NAME_MAX = os.pathconf("/", "PC_NAME_MAX")
EXAMPLES = 20
"""Examples per property (below the profile's 50: the unit tier's time budget)."""


@pytest.fixture(scope="module")
def shared_world():
    """One world for every example of a property: each refused command is checked to change nothing in it."""
    with world() as root:
        yield root


# --- generated paths ----------------------------------------------------------------------------------

components = st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="/\0"), min_size=1,
                     max_size=8)
names = components.filter(lambda c: c not in (".", ".."))
"""A name that is not the directory it is in, nor its parent ("d/./gains.yaml" is "d/gains.yaml")."""
tails = st.lists(components, max_size=2).map(lambda parts: "".join("/" + p for p in parts))
long_names = st.builds(lambda c, n: c * n, st.characters(blacklist_categories=("Cs",), blacklist_characters="/\0"),
                       st.integers(NAME_MAX + 1, NAME_MAX + 40))
with_nul = st.builds(lambda a, b: f"d/{a}\0{b}", st.text(max_size=4), st.text(max_size=4))

UNDER_A_FILE = st.builds(lambda t: "f/x" + t, tails)
UNDER_A_LOOP = st.builds(lambda t: "loop" + t, tails)
UNDER_A_DANGLING_LINK = st.builds(lambda t: "dangling" + t, tails)
UNDER_A_DEVICE = st.builds(lambda t: "/dev/null/x" + t, tails)
LONG = st.one_of(long_names.map(lambda n: "d/" + n), st.builds(lambda n, t: n + t, long_names, tails))
EVERYWHERE = [UNDER_A_FILE, UNDER_A_LOOP, UNDER_A_DANGLING_LINK, UNDER_A_DEVICE, LONG, with_nul,
              st.just(""), st.just("fifo")]

bad_output_dirs = st.one_of(*EVERYWHERE, st.sampled_from(["f", "cfg.yaml", "/dev/null", "/proc", "sweep"]),
                            st.builds(lambda t: "/proc/vs-orchestrate-none" + t, tails),
                            st.builds(lambda t: "/sys/vs-orchestrate-none" + t, tails))
bad_input_files = st.one_of(*EVERYWHERE, st.sampled_from(["d", ".", "/dev/null", "/proc", "loop", "dangling"]),
                            st.builds(lambda n: "d/" + n, names))
bad_output_files = st.one_of(*EVERYWHERE, st.sampled_from(["d", ".", "/dev/null", "other.yaml", "bad.yaml",
                                                           "binary.yaml", "f", "cfg.yaml", "loop", "dangling"]),
                             st.builds(lambda n: "d/" + n + "/gains.yaml", names),
                             st.builds(lambda n: "/proc/vs-" + n + ".yaml", names))
bad_report_dirs = st.one_of(*EVERYWHERE, st.sampled_from(["f", "d", ".", "/dev/null", "loop", "dangling", "sweep"]),
                            st.builds(lambda n: "d/" + n, names))


@settings(max_examples=EXAMPLES)
@given(out=bad_output_dirs, engine=st.sampled_from(["batch", "graph"]))
def test_sweep_refuses_every_out_that_cannot_be_a_results_directory(shared_world, out, engine):
    assert_refused(["sweep", "--config", "cfg.yaml", "--out", out, "--engine", engine, *QUICK], shared_world, "--out")


@settings(max_examples=EXAMPLES)
@given(config=bad_input_files)
def test_sweep_refuses_every_config_that_is_not_a_readable_file(shared_world, config):
    assert_refused(["sweep", "--config", config, "--out", "new", *QUICK], shared_world, "--config")


@settings(max_examples=EXAMPLES)
@given(out=bad_output_files, methods=st.sampled_from([[], ["--methods", "ibvs"]]), check=st.booleans())
def test_calibrate_refuses_every_out_that_is_not_a_gains_file_to_write(shared_world, out, methods, check):
    assert_refused(["calibrate", "--out", out, *methods, *(["--check"] if check else [])], shared_world, "--out")


@settings(max_examples=EXAMPLES)
@given(where=bad_report_dirs)
def test_report_refuses_every_dir_that_is_not_a_sweep_directory(shared_world, where):
    assert_refused(["report", where, "--workers", "1", "--no-progress"], shared_world, "DIR")


# --- the filed defects --------------------------------------------------------------------------------

def test_sweep_refuses_an_out_that_is_a_file():
    with world() as root:
        err = assert_refused(["sweep", "--config", "cfg.yaml", "--out", "f"], root, "--out f")
        assert "is a regular file, not a directory" in err


def test_sweep_refuses_an_out_under_a_file():
    with world() as root:
        err = assert_refused(["sweep", "--config", "cfg.yaml", "--out", "f/results"], root, "--out f/results")
        assert "f is a regular file, not a directory" in err


@pytest.mark.parametrize("out,why", [("/dev/null", "is a character device, not a directory"),
                                     ("/dev/null/results", "/dev/null is a character device"),
                                     ("/proc/vs-results", "cannot create a directory in /proc"),
                                     ("/proc", "cannot write in it")])
def test_sweep_refuses_an_unwritable_or_special_out(out, why):
    with world() as root:
        assert why in assert_refused(["sweep", "--config", "cfg.yaml", "--out", out], root, f"--out {out}")


def test_sweep_refuses_an_empty_out_instead_of_writing_into_the_working_directory():
    with world() as root:
        assert "--out: empty path" in assert_refused(["sweep", "--config", "cfg.yaml", "--out", ""], root, "--out")


def test_sweep_refuses_an_out_holding_the_wrong_kind_where_it_writes():
    with world() as root:
        err = assert_refused(["sweep", "--config", "cfg.yaml", "--out", "sweep"], root, "--out sweep")
        assert "sweep/results.csv is a directory, where a regular file belongs" in err
        (root / "d" / "figures").write_text("not a directory\n")
        err = assert_refused(["sweep", "--config", "cfg.yaml", "--out", "d"], root, "--out d")
        assert "d/figures is a regular file, where a directory belongs" in err


def test_calibrate_refuses_an_out_that_is_a_directory():
    with world() as root:
        assert "is a directory, not a regular file" in assert_refused(["calibrate", "--out", "d"], root, "--out d")


def test_calibrate_refuses_an_unwritable_out():
    with world() as root:
        err = assert_refused(["calibrate", "--out", "/proc/vs-gains.yaml"], root, "--out /proc/vs-gains.yaml")
        assert "cannot create a file in /proc" in err
        err = assert_refused(["calibrate", "--out", "d/missing/gains.yaml"], root, "--out d/missing/gains.yaml")
        assert "directory d/missing does not exist" in err


@pytest.mark.parametrize("name,found", [("other.yaml", "holds the key(s) 'colour'"),
                                        ("cfg.yaml", "holds the key(s) 'depth_modes', 'methods', 'noise_px'"),
                                        ("bad.yaml", "holds text that is not YAML (line 2)"),
                                        ("binary.yaml", "holds binary data"),
                                        ("f", "holds a YAML str ('x')")])
def test_calibrate_refuses_to_overwrite_a_yaml_that_is_not_a_gains_file(name, found):
    with world() as root:
        err = assert_refused(["calibrate", "--out", name], root, f"--out {name}: {found}, not a gains file")
        assert "refusing to overwrite it" in err


def test_a_gains_file_is_recognised_and_an_empty_one_holds_nothing(tmp_path):
    """What calibrate may overwrite: the committed gains file (read back as its table) or an empty file."""
    target = tmp_path / "gains.yaml"
    shutil.copy(gains.default_gains_path(), target)
    assert _stored_gains(target, "overwrite") == yaml.safe_load(target.read_text())
    target.write_text("")
    assert _stored_gains(target, "overwrite") == {}
    assert _stored_gains(tmp_path / "absent.yaml", "overwrite") == {}


def test_calibrate_check_refuses_a_missing_file():
    with world() as root:
        err = assert_refused(["calibrate", "--out", "d/gains.yaml", "--check"], root, "--out d/gains.yaml")
        assert "does not exist" in err


def test_config_that_is_a_fifo_is_refused_without_opening_it():
    with world() as root:
        err = assert_refused(["sweep", "--config", "fifo", "--out", "new"], root, "--config fifo")
        assert "is a FIFO, not a regular file" in err


@pytest.mark.parametrize("where,why", [("missing", "does not exist"), ("f", "is a regular file, not a directory"),
                                       ("d", "no config.yaml; not a sweep directory"),
                                       ("sweep", "sweep/results.csv is a directory")])
def test_report_refuses_a_dir_that_is_not_a_sweep_directory(where, why):
    with world() as root:
        assert why in assert_refused(["report", where], root, f"DIR {where}")


def test_bag_directory_that_cannot_be_created_is_an_error_at_start_up():
    """A file named ``bags`` where the graph engine records: refused before any node starts (the bags of
    every episode were lost without a word, exit 0)."""
    with world() as root:
        (root / "bags").write_text("a file\n")
        err = assert_refused(["episode", "--engine", "graph", "--method", "ibvs", "--task", "t1", "--value", "30"],
                             root, "bag directory bags: is a regular file, not a directory")
        (root / "out").mkdir()
        (root / "out" / "bags").write_text("a file\n")
        err = assert_refused(["sweep", "--engine", "graph", "--config", "cfg.yaml", "--out", "out", *QUICK], root,
                             "--out out: out/bags is a regular file, where a directory belongs")
        assert err


def test_a_path_with_a_newline_is_reported_on_one_line():
    with world() as root:
        err = assert_refused(["sweep", "--config", "two\nlines.yaml", "--out", "new"], root, "'two\\nlines.yaml'")
        assert "does not exist" in err


def test_a_writable_out_passes_and_is_not_created_by_the_check(tmp_path):
    """The checks accept what a sweep writes into, and create nothing themselves."""
    out = tmp_path / "a" / "b"
    assert paths.output_dir("--out", out) == out and not (tmp_path / "a").exists()
    (tmp_path / "a").mkdir()
    assert paths.output_dir("--out", tmp_path / "a", dirs=["parts"], files=["results.csv"]) == tmp_path / "a"
    assert paths.output_file("--out", tmp_path / "a" / "gains.yaml") == tmp_path / "a" / "gains.yaml"
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a"]
