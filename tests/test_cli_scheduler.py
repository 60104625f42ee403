"""``vs-orchestrate sweep --scheduler``: an address dask cannot use, or where no scheduler answers, is refused
before any work starts, in one line, exit 2, within seconds (issue 11, item 6: it blocked for 60 s, or
ended in a traceback after 30 s).

Node tier: importing distributed costs about a second, more than the unit tier's budget allows.
"""

from __future__ import annotations

import socket

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vs_orchestrator import sweep

from cli_harness import assert_refused, world

pytestmark = pytest.mark.node

NEW = ["sweep", "--config", "cfg.yaml", "--out", "new", "--no-progress"]


@pytest.fixture(scope="module")
def shared_world():
    with world() as root:
        yield root


def free_port() -> int:
    """A loopback port nothing listens on (bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_scheduler_that_is_not_a_url_is_refused_at_once(shared_world):
    assert_refused([*NEW, "--scheduler", "not-a-url"], shared_world, "--scheduler not-a-url: expected scheme://host:port")


def test_scheduler_where_nothing_listens_is_refused_at_once(shared_world):
    address = f"tcp://127.0.0.1:{free_port()}"
    err = assert_refused([*NEW, "--scheduler", address], shared_world,
                         f"--scheduler {address}: nothing answers at 127.0.0.1:")
    assert "refused" in err


@settings(max_examples=30)
@given(address=st.one_of(
    st.builds(lambda s, p: f"{s}://127.0.0.1:{p}", st.sampled_from(["tcp", "tls", "ws"]),
              st.one_of(st.integers(max_value=0), st.integers(min_value=65536))),
    st.builds(lambda s: f"{s}://127.0.0.1:8786", st.sampled_from(["http", "udp", "inproc", "file", "TCP"])),
    st.builds(lambda h: f"tcp://{h}", st.sampled_from(["", ":8786", "127.0.0.1", "127.0.0.1:", "127.0.0.1:x",
                                                       "[::1", "127.0.0.1:8786/path"])),
    st.just(""),
))
def test_scheduler_addresses_that_dask_cannot_use_are_refused(shared_world, address):
    assert_refused([*NEW, "--scheduler", address], shared_world, "--scheduler")


def test_scheduler_that_accepts_but_never_answers_is_refused_after_the_timeout():
    with socket.socket() as silent:
        silent.bind(("127.0.0.1", 0))
        silent.listen()
        address = f"tcp://127.0.0.1:{silent.getsockname()[1]}"
        with pytest.raises(ValueError, match=r"no Dask scheduler answered within 0.2 s"):
            sweep.check_scheduler(address, timeout=0.2)
